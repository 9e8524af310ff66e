// LeRobot calibrations in and out (lerobot_calibration.hpp): the import reproduces LeRobot's own
// tick <-> degree formulas (written here from its definition, not from our code), ranges become
// joint limits, drive_mode reverses the ticks, import -> export gives back the same file, a
// calibration made in telearm exports to a file LeRobot's format accepts and that maps the same
// joint angles to the same raw ticks, names are matched (then by id order), and garbage files
// are refused naming the motor and the field. Also: telearm's own files with bus fields.
#include "telearm/model/model_file.hpp"
#include "telearm/station/calibration.hpp"
#include "telearm/station/lerobot_calibration.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>

namespace telearm {
namespace {

using nlohmann::json;
constexpr double kDeg = M_PI / 180;

// A calibration as LeRobot writes it for an SO-101 (numbers of the kind its homing gives).
json so101_file() {
  return json::parse(R"({
    "shoulder_pan":  {"id": 1, "drive_mode": 0, "homing_offset": -1234, "range_min": 800,  "range_max": 3300},
    "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": 512,   "range_min": 900,  "range_max": 3200},
    "elbow_flex":    {"id": 3, "drive_mode": 1, "homing_offset": 37,    "range_min": 850,  "range_max": 3050},
    "wrist_flex":    {"id": 4, "drive_mode": 0, "homing_offset": -900,  "range_min": 870,  "range_max": 3150},
    "wrist_roll":    {"id": 5, "drive_mode": 0, "homing_offset": 1500,  "range_min": 0,    "range_max": 4095},
    "gripper":       {"id": 6, "drive_mode": 0, "homing_offset": 1024,  "range_min": 2020, "range_max": 3400}
  })");
}

// The bus backend's map (bus_backend.hpp), written out: Present tick for a joint angle.
double present_tick(const Calibration& c, int joint, double q_deg) {
  const JointCalibration& j = c.joints[static_cast<std::size_t>(joint)];
  const double servo_deg = c.servo_deg(joint, q_deg * kDeg);
  return j.bus->center_tick + j.bus->dir() * (servo_deg - 90) * 4096.0 / 360.0;
}

TEST(LerobotCalibration, ImportIsLerobotsOwnMapAndItsRangesAreTheJointLimits) {
  const RobotModel model = load_model("so101");
  ASSERT_EQ(model.dof(), 5);
  const LerobotImport r = import_lerobot_calibration(so101_file(), model, "so101.json");
  EXPECT_TRUE(r.notes.empty()) << r.notes.front();
  const Calibration& c = r.calibration;
  const char* names[] = {"shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"};
  for (int i = 0; i < 5; ++i) {
    const json m = so101_file()[names[i]];
    const JointCalibration& j = c.joints[static_cast<std::size_t>(i)];
    EXPECT_EQ(model.actuated_joint(i).name, names[i]);
    EXPECT_EQ(j.servo_channel, i);
    ASSERT_TRUE(j.bus);
    EXPECT_EQ(j.bus->id, m["id"].get<int>());
    EXPECT_EQ(j.bus->homing_offset, m["homing_offset"].get<int>());
    const double lo = m["range_min"], hi = m["range_max"], mid = (lo + hi) / 2;
    // LeRobot (motors_bus.py, DEGREES): deg = (present - mid) * 360 / 4095; its inverse
    // present = deg * 4095 / 360 + mid; drive_mode 1 read here as reversed.
    const double sgn = m["drive_mode"].get<int>() == 1 ? -1 : 1;
    for (double q_deg : {-40.0, -3.5, 0.0, 12.25, 60.0})
      EXPECT_NEAR(present_tick(c, i, q_deg), mid + sgn * q_deg * 4095 / 360, 1e-9) << names[i] << " at " << q_deg;
    // The range is the joint's limits: +-(range_max - range_min) / 2 ticks around mid.
    double qlo = 0, qhi = 0;
    c.joint_range_rad(i, qlo, qhi);
    const double half_deg = (hi - lo) / 2 * 360 / 4095;
    EXPECT_NEAR(qlo / kDeg, -half_deg, 1e-9) << names[i];
    EXPECT_NEAR(qhi / kDeg, half_deg, 1e-9) << names[i];
  }
  EXPECT_EQ(c.joints[2].bus->dir(), -1);  // elbow_flex: drive_mode 1
  EXPECT_EQ(c.gripper_channel, 5);
  ASSERT_TRUE(c.gripper_bus);
  EXPECT_EQ(c.gripper_bus->id, 6);
  // The gripper's 0 % (closed) .. 100 % (open) are range_min .. range_max.
  const auto grip = c.gripper_servo_deg();
  ASSERT_TRUE(grip);
  const double mid_g = (2020 + 3400) / 2.0;
  EXPECT_NEAR(grip->first, 90 + (2020 - mid_g) * 360 / 4096, 1e-9);
  EXPECT_NEAR(grip->second, 90 + (3400 - mid_g) * 360 / 4096, 1e-9);
}

TEST(LerobotCalibration, ImportThenExportGivesBackTheSameFile) {
  const RobotModel model = load_model("so101");
  const LerobotImport r = import_lerobot_calibration(so101_file(), model, "so101.json");
  EXPECT_EQ(export_lerobot_calibration(r.calibration, model).doc, so101_file());
  // Also through telearm's own file format (what --import-lerobot writes).
  const Calibration again = Calibration::from_json(json::parse(r.calibration.to_json().dump()));
  EXPECT_EQ(export_lerobot_calibration(again, model).doc, so101_file());
  const LerobotExport e = export_lerobot_calibration(again, model);
  EXPECT_TRUE(e.notes.empty());
}

// A calibration made in telearm (the generic one, then offsets and a reversed joint as the
// calibration procedure would leave them) exports to a valid LeRobot file, and importing that
// maps every joint angle in range to the same raw tick (Present + Homing_Offset, Feetech).
TEST(LerobotCalibration, TelearmCalibrationExportsToAFileMappingTheSameTicks) {
  const RobotModel model = load_model("so101");
  Calibration c = Calibration::default_for(model);
  c.record_offset(0, 10 * kDeg, 95.5);  // q 10 deg at servo 95.5: offset 85.5
  c.joints[1].sign = -1;                // a reversed joint
  c.record_offset(3, 0, 101.3);
  const LerobotExport e = export_lerobot_calibration(c, model);
  ASSERT_EQ(e.doc.size(), 6u);
  for (const auto& [name, m] : e.doc.items()) {
    for (const char* f : {"id", "drive_mode", "homing_offset", "range_min", "range_max"}) {
      ASSERT_TRUE(m.contains(f)) << name << " " << f;
      EXPECT_TRUE(m[f].is_number_integer()) << name << " " << f << " " << m[f].dump();
    }
  }
  EXPECT_EQ(e.doc["shoulder_lift"]["drive_mode"], 1);
  EXPECT_EQ(e.doc["shoulder_pan"]["drive_mode"], 0);
  EXPECT_NO_THROW(parse_lerobot_calibration(e.doc, "export"));
  const Calibration back = import_lerobot_calibration(e.doc, model, "export").calibration;
  std::mt19937 rng(13);
  for (int i = 0; i < model.dof(); ++i) {
    double lo = 0, hi = 0, lo2 = 0, hi2 = 0;
    c.joint_range_rad(i, lo, hi);
    back.joint_range_rad(i, lo2, hi2);
    // The exported range is symmetric about q = 0 and inside the original one.
    EXPECT_GE(lo2, lo - 1e-9);
    EXPECT_LE(hi2, hi + 1e-9);
    EXPECT_NEAR(lo2, -hi2, 0.1 * kDeg);
    EXPECT_GT(hi2 - lo2, 100 * kDeg) << i;  // still most of the generic +-90 deg
    std::uniform_real_distribution<double> q(lo2 / kDeg, hi2 / kDeg);
    for (int k = 0; k < 20; ++k) {
      const double q_deg = q(rng);
      // Raw tick in telearm's calibration (bus defaults: centre 2048, dir +1, homing 0).
      const double raw_telearm = 2048 + (c.servo_deg(i, q_deg * kDeg) - 90) * 4096 / 360;
      const double raw_back = present_tick(back, i, q_deg) + back.joints[static_cast<std::size_t>(i)].bus->homing_offset;
      EXPECT_NEAR(raw_back, raw_telearm, 0.5 + 0.03 * std::abs(q_deg)) << "joint " << i << " at " << q_deg;
    }
  }
}

// The calibration procedure on an imported calibration: a bus servo's range reaches past the
// hobby servo's 0..180 deg (wrist_roll 0..4095 is servo -90..270), and references there count.
TEST(LerobotCalibration, TheProcedureTakesReferencesAcrossTheBusServosRange) {
  const RobotModel model = load_model("so101");
  CalibrationProcedure p(import_lerobot_calibration(so101_file(), model, "so101.json").calibration);
  const JointCalibrationFit f = p.record(4, 0, 95);  // wrist_roll at q = 0 sat at servo 95 deg
  EXPECT_NEAR(f.offset_servo_deg, 95, 1e-9);
  EXPECT_NO_THROW(p.record(4, 150 * kDeg, 95 + 150 * kLerobotScale));  // servo 244.9 deg
  EXPECT_NEAR(p.calibration().joints[4].scale, kLerobotScale, 1e-9);
  try {
    p.record(4, 170 * kDeg, 275);
    FAIL() << "servo 275 deg accepted on a joint whose servo range ends at 270";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("the servo angle must be within -89.9"), std::string::npos) << e.what();
  }
  // A hobby-servo joint still stops at 0..180 (shoulder_pan's range here is servo ~-20..200: the wider one).
  CalibrationProcedure plain(Calibration::default_for(model));
  EXPECT_THROW(plain.record(0, 0, 181), std::invalid_argument);
}

TEST(LerobotCalibration, NamesThatDifferAreMatchedByIdOrderAndSaidSo) {
  const RobotModel model = load_model("so101");
  json f = so101_file();
  f["pan"] = f["shoulder_pan"];  // renamed, still id 1
  f.erase("shoulder_pan");
  f["jaw_motor"] = f["gripper"];  // renamed, id 6
  f.erase("gripper");
  const LerobotImport r = import_lerobot_calibration(f, model, "koch.json");
  ASSERT_EQ(r.notes.size(), 1u);
  EXPECT_NE(r.notes[0].find("'pan' (id 1) -> 'shoulder_pan'"), std::string::npos) << r.notes[0];
  EXPECT_NE(r.notes[0].find("'jaw_motor' (id 6) -> 'gripper'"), std::string::npos) << r.notes[0];
  EXPECT_EQ(r.calibration.joints[0].bus->id, 1);
  EXPECT_EQ(r.calibration.gripper_bus->id, 6);
  // Export keeps the file's motor names.
  EXPECT_EQ(export_lerobot_calibration(r.calibration, model).doc, f);
}

TEST(LerobotCalibration, UnmappableMotorsAndJointsWithoutAMotorAreNamed) {
  const RobotModel model = load_model("so101");
  json f = so101_file();
  f["extra_a"] = {{"id", 7}, {"drive_mode", 0}, {"homing_offset", 0}, {"range_min", 10}, {"range_max", 20}};
  try {
    import_lerobot_calibration(f, model, "seven.json");
    FAIL() << "seven motors on six servos accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("motors the model 'so101_new_calib' has no joint for: 'extra_a (id 7)'"), std::string::npos) << e.what();
  }
  json g = so101_file();
  g.erase("wrist_flex");
  g.erase("elbow_flex");
  try {
    import_lerobot_calibration(g, model, "four.json");
    FAIL() << "two joints without a motor accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("joints without a motor: 'elbow_flex', 'wrist_flex'"), std::string::npos) << e.what();
  }
  // No gripper motor: allowed, said, the gripper not driven.
  json h = so101_file();
  h.erase("gripper");
  const LerobotImport r = import_lerobot_calibration(h, model, "nogrip.json");
  EXPECT_EQ(r.calibration.gripper_channel, -1);
  ASSERT_EQ(r.notes.size(), 1u);
  EXPECT_NE(r.notes[0].find("no gripper motor"), std::string::npos);
}

void expect_refused(const json& doc, const std::string& needle) {
  try {
    parse_lerobot_calibration(doc, "f.json");
    ADD_FAILURE() << "accepted: " << doc.dump();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << "message: " << e.what() << "\nexpected to contain: " << needle;
  }
}

TEST(LerobotCalibration, GarbageIsRefusedNamingTheMotorAndTheField) {
  expect_refused(json::array({1, 2}), "expected a LeRobot calibration: a JSON object of motors");
  expect_refused(json::object(), "got an empty object");
  expect_refused(json{{"shoulder_pan", 3}}, "motor 'shoulder_pan': expected an object");
  auto with = [](const char* motor, const char* field, json value) {
    json f = so101_file();
    if (value.is_discarded()) f[motor].erase(field);
    else f[motor][field] = value;
    return f;
  };
  expect_refused(with("elbow_flex", "range_min", json(json::value_t::discarded)), "motor 'elbow_flex': missing field 'range_min'");
  expect_refused(with("wrist_flex", "range_max", 3150.5), "motor 'wrist_flex': field 'range_max' must be an integer 0..4095, got 3150.5");
  expect_refused(with("wrist_flex", "range_max", "3150"), "motor 'wrist_flex': field 'range_max' must be an integer");
  expect_refused(with("shoulder_lift", "range_min", 3200), "motor 'shoulder_lift': range_min (3200) must be below range_max (3200)");
  expect_refused(with("shoulder_lift", "range_max", 4096), "motor 'shoulder_lift': field 'range_max' must be an integer 0..4095, got 4096");
  expect_refused(with("shoulder_lift", "range_min", -1), "motor 'shoulder_lift': field 'range_min' must be an integer 0..4095, got -1");
  expect_refused(with("gripper", "drive_mode", 2), "motor 'gripper': field 'drive_mode' must be 0 (normal) or 1 (reversed), got 2");
  expect_refused(with("gripper", "id", 254), "motor 'gripper': field 'id' must be an integer 0..253, got 254");
  expect_refused(with("gripper", "homing", 3), "motor 'gripper': unknown field 'homing'");
  expect_refused(with("wrist_roll", "id", 2), "field 'id': 2 is also the id of motor");
}

TEST(LerobotCalibration, ShapeDetection) {
  EXPECT_TRUE(is_lerobot_calibration(so101_file()));
  EXPECT_TRUE(is_lerobot_calibration(json{{"m", {{"id", 1}}}}));  // incomplete: detected, then refused by the parser
  EXPECT_FALSE(is_lerobot_calibration(Calibration::default_for(load_model("so101")).to_json()));
  EXPECT_FALSE(is_lerobot_calibration(json::object()));
  EXPECT_FALSE(is_lerobot_calibration(json{{"shoulder_pan", {{"servo_channel", 0}}}}));
}

TEST(CalibrationBusFields, OldFilesLoadUnchangedAndBusFieldsRoundTrip) {
  const RobotModel model = load_model("so101");
  const Calibration plain = Calibration::default_for(model);
  const json old_file = plain.to_json();
  EXPECT_FALSE(old_file.contains("gripper_bus"));
  for (const json& j : old_file["joints"]) EXPECT_FALSE(j.contains("bus"));
  const Calibration loaded = Calibration::from_json(old_file);
  EXPECT_FALSE(loaded.has_bus_map());
  EXPECT_EQ(loaded.to_json(), old_file);

  const Calibration imported = import_lerobot_calibration(so101_file(), model, "so101.json").calibration;
  EXPECT_TRUE(imported.has_bus_map());
  const json doc = imported.to_json();
  EXPECT_EQ(doc["joints"][2]["bus"]["drive_mode"], 1);
  EXPECT_EQ(doc["joints"][0]["bus"]["motor"], "shoulder_pan");
  EXPECT_EQ(Calibration::from_json(doc).to_json(), doc);
}

TEST(CalibrationBusFields, BadBusFieldsAreRefused) {
  const RobotModel model = load_model("so101");
  const json good = import_lerobot_calibration(so101_file(), model, "so101.json").calibration.to_json();
  auto refused = [&](json doc, const std::string& needle, bool at_validate) {
    try {
      const Calibration c = Calibration::from_json(doc, "cal.json");
      if (!at_validate) ADD_FAILURE() << "from_json accepted " << needle;
      c.validate(model);
      ADD_FAILURE() << "accepted: " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  json d = good;
  d["joints"][1]["bus"]["drive_mode"] = -1;
  refused(d, "cal.json: joints[1].bus: field 'drive_mode' must be an integer 0..1, got -1", false);
  d = good;
  d["joints"][1]["bus"]["range_min_tick"] = 3300;
  refused(d, "bus range must satisfy 0 <= range_min_tick < range_max_tick <= 4095, got 3300 .. 3200", false);
  d = good;
  d["joints"][1]["bus"]["id"] = 4;
  refused(d, "joint 3 ('wrist_flex'): bus id 4 is used twice", true);
  d = good;
  d["gripper_bus"]["frame"] = 1;
  refused(d, "gripper_bus: unknown key 'frame'", false);
}

}  // namespace
}  // namespace telearm
