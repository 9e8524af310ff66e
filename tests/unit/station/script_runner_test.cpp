// ScriptRunner on a Station with the sim backend, fed from in-memory streams: bad lines of every
// class are answered in order and the session goes on; an input that fails part way is answered
// up to there, then the runner throws (after the final state) so the caller can stop the station.
#include "telearm/station/script_runner.hpp"

#include "telearm/model/builtin_models.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <sstream>
#include <stdexcept>
#include <streambuf>
#include <unistd.h>

namespace telearm::station {
namespace {

using nlohmann::json;
using namespace std::chrono_literals;

// Gives `text`, then fails the next read as a broken device would.
class FailingBuf : public std::streambuf {
 public:
  explicit FailingBuf(std::string text) : text_(std::move(text)) { setg(text_.data(), text_.data(), text_.data() + text_.size()); }

 protected:
  int_type underflow() override { throw std::runtime_error("device gone"); }

 private:
  std::string text_;
};

class ScriptRunnerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const RobotModel model = thesis_5dof_model();
    StationOptions o;
    o.recording_db = db_;
    station = std::make_unique<Station>(model, Calibration::thesis_default(model), make_backend("sim", {}), o, Scene{});
    station->start(5s);
    ASSERT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s));
  }
  void TearDown() override {
    if (station) station->stop();
    std::remove(db_.c_str());
  }
  std::vector<json> replies(const std::string& out) {
    std::vector<json> r;
    std::istringstream in(out);
    std::string line;
    while (std::getline(in, line)) {
      json j = json::parse(line);  // throws (fails the test) on anything that is not JSON
      if (j["type"] == "reply") r.push_back(std::move(j));
    }
    return r;
  }

  std::string db_ = "/tmp/telearm_script_runner_test_" + std::to_string(::getpid()) + ".sqlite";
  std::unique_ptr<Station> station;
};

TEST_F(ScriptRunnerTest, BadLinesAreAnsweredAndTheSessionGoesOn) {
  std::string deep = R"({"type":"arm","x":)";
  deep.append(1000, '[');
  std::istringstream in(std::string(R"({"type":"arm","id":"a"})") + "\n" +
                        R"({"type":"heartbeat","x":-1e999})" + "\n" +
                        "{\"type\":\"heartbeat\",\"x\":\"\xc3\"}\n" + deep + "\n" +
                        R"({"type":"heartbeat","t_s":1e300,"id":7})" + "\n" +
                        R"({"type":"wait","s":1e300})" + "\n" +
                        R"({"type":"disarm"})" + "\n");
  std::ostringstream out;
  ScriptRunner runner(*station, {0, 0});
  const ScriptSummary sum = runner.run(in, out);
  EXPECT_EQ(sum.lines, 7);
  EXPECT_EQ(sum.errors, 5);
  const std::vector<json> r = replies(out.str());
  ASSERT_EQ(r.size(), 7u) << out.str();
  const char* want[] = {nullptr, "line 2: number out of range", "line 3: not UTF-8", "line 4: nested too deep", "line 5: \"t_s\": expected",
                        "wait: \"s\": expected a number in [0, 3600]", nullptr};
  for (size_t i = 0; i < r.size(); ++i) {
    EXPECT_EQ(r[i]["line"], i + 1);
    if (want[i] == nullptr) {
      EXPECT_TRUE(r[i]["ok"].get<bool>()) << r[i].dump();
    } else {
      EXPECT_NE(r[i]["error"].get<std::string>().find(want[i]), std::string::npos) << r[i].dump();
    }
  }
  EXPECT_EQ(r[4]["id"], 7);  // a refused t_s still answers with the line's id
  // The arm was armed by line 1 and the disarm after the bad lines ran (the loop publishes it).
  EXPECT_TRUE(station->wait_for([](const StationSnapshot& x) { return x.state == StationState::idle; }, 3s))
      << to_string(station->snapshot().state);
}

TEST_F(ScriptRunnerTest, FailingInputIsAnsweredUpToThereThenThrows) {
  FailingBuf buf(std::string(R"({"type":"arm"})") + "\nnot json\n");
  std::istream in(&buf);
  std::ostringstream out;
  ScriptRunner runner(*station, {0, 0});
  try {
    (void)runner.run(in, out);
    FAIL() << "no exception; output: " << out.str();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("reading the script's input failed"), std::string::npos) << e.what();
  }
  const std::vector<json> r = replies(out.str());
  ASSERT_EQ(r.size(), 2u) << out.str();
  EXPECT_TRUE(r[0]["ok"].get<bool>());
  EXPECT_EQ(r[1]["line"], 2);
  const std::string text = out.str();
  ASSERT_GT(text.size(), 2u);
  EXPECT_EQ(json::parse(text.substr(text.rfind('\n', text.size() - 2) + 1))["type"], "state") << "no final state";
}

}  // namespace
}  // namespace telearm::station
