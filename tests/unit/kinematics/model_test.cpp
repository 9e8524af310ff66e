// RobotModel, built-in models and the model file: construction, validation messages, round trip.
#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/model/builtin_models.hpp"
#include "telearm/model/model_file.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include "random_configs.hpp"

namespace telearm {
namespace {

using nlohmann::json;

std::string error_of(const json& doc) {
  try {
    model_from_json(doc, "test.json");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(BuiltinModels, ThesisArmsHaveTheSpecDimensions) {
  const RobotModel m6 = thesis_6dof_model(), m5 = thesis_5dof_model();
  EXPECT_EQ(m6.dof(), 6);
  EXPECT_EQ(m5.dof(), 5);
  EXPECT_EQ(m5.joints().size(), 6u);
  EXPECT_EQ(m5.joints()[3].type, JointType::fixed);
  EXPECT_DOUBLE_EQ(m6.joints()[1].dh->a_mm, 136.3);
  EXPECT_DOUBLE_EQ(m6.joints()[2].dh->a_mm, 135.7);
  EXPECT_DOUBLE_EQ(m6.joints()[5].dh->d_mm, 128.2);
  EXPECT_TRUE(m6.within_limits(m6.home()));
}

TEST(BuiltinModels, UnknownNameListsTheKnownOnes) {
  try {
    load_model("thesis-7dof");
    FAIL() << "expected an exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("thesis-6dof"), std::string::npos) << e.what();
  }
}

TEST(RobotModel, RejectsBadRows) {
  RobotModel::DhJointSpec row{"j1", JointType::revolute, {0, 0, 0, 0}, 1.0, -1.0, 0, 0, 0};
  EXPECT_THROW(RobotModel::from_dh("m", DhConvention::standard, {row}), std::invalid_argument);
  row.min = -1;
  row.max = 1;
  row.dh.a_mm = std::nan("");
  EXPECT_THROW(RobotModel::from_dh("m", DhConvention::standard, {row}), std::invalid_argument);
  row.dh.a_mm = 0;
  row.home = 2;
  EXPECT_THROW(RobotModel::from_dh("m", DhConvention::standard, {row}), std::invalid_argument);
  EXPECT_THROW(RobotModel::from_dh("m", DhConvention::standard, {}), std::invalid_argument);
}

TEST(ModelFile, SaveLoadRoundTripKeepsKinematics) {
  for (const RobotModel& m : {thesis_6dof_model(), thesis_5dof_model()}) {
    const auto path = std::filesystem::temp_directory_path() / ("telearm_model_" + m.name() + ".json");
    save_model_file(m, path.string());
    const RobotModel back = load_model(path.string());
    std::filesystem::remove(path);
    EXPECT_EQ(back.name(), m.name());
    ASSERT_EQ(back.dof(), m.dof());
    std::mt19937_64 rng(11);
    for (int k = 0; k < 100; ++k) {
      const auto q = testing::random_config(m, rng);
      EXPECT_TRUE(tool_pose(m, q).isApprox(tool_pose(back, q), 1e-12));
    }
    EXPECT_TRUE(back.lower_limits().isApprox(m.lower_limits()));
    EXPECT_TRUE(back.home().isApprox(m.home()));
  }
}

json valid_doc() { return model_to_json(thesis_6dof_model()); }

TEST(ModelFile, MissingFieldIsNamed) {
  json d = valid_doc();
  d["joints"][1].erase("a_mm");
  const std::string e = error_of(d);
  EXPECT_NE(e.find("joints[1]"), std::string::npos) << e;
  EXPECT_NE(e.find("'a_mm'"), std::string::npos) << e;
}

TEST(ModelFile, UnknownKeyIsNamed) {
  json d = valid_doc();
  d["joints"][0]["max_degs"] = 10;
  const std::string e = error_of(d);
  EXPECT_NE(e.find("unknown key 'max_degs'"), std::string::npos) << e;
  d = valid_doc();
  d["colour"] = "red";
  EXPECT_NE(error_of(d).find("unknown key 'colour'"), std::string::npos);
}

TEST(ModelFile, NonNumbersAndBadLimitsAreRejected) {
  json d = valid_doc();
  d["joints"][2]["d_mm"] = "zero";
  EXPECT_NE(error_of(d).find("'d_mm' must be a finite number"), std::string::npos) << error_of(d);
  d = valid_doc();
  d["joints"][2]["min_deg"] = 50;
  d["joints"][2]["max_deg"] = -50;
  EXPECT_NE(error_of(d).find("min <= max"), std::string::npos) << error_of(d);
  d = valid_doc();
  d["convention"] = "dh_weird";
  EXPECT_NE(error_of(d).find("dh_standard"), std::string::npos);
  d = valid_doc();
  d["telearm_model"] = 2;
  EXPECT_NE(error_of(d).find("format version"), std::string::npos);
  d = valid_doc();
  d["joints"] = json::array();
  EXPECT_NE(error_of(d).find("non-empty"), std::string::npos);
}

TEST(ModelFile, BrokenJsonAndMissingFileGiveMessages) {
  const auto path = std::filesystem::temp_directory_path() / "telearm_broken_model.json";
  std::ofstream(path) << "{\"name\": ";
  try {
    load_model(path.string());
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("not valid JSON"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
  EXPECT_THROW(load_model("/nonexistent/dir/model.json"), std::invalid_argument);
}

}  // namespace
}  // namespace telearm
