// `telearm script` and `telearm replay` as real subprocesses on the sim backend: every line gets
// one reply, a bad line an error that changes nothing, and a recorded session replays.
#include "run_command.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sstream>
#include <vector>

using nlohmann::json;
using telearm::testing::run_command;

namespace {

struct ScriptOutput {
  std::vector<json> replies, states;
};

ScriptOutput parse(const std::string& out) {
  ScriptOutput r;
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line)) {
    const json j = json::parse(line);
    (j["type"] == "state" ? r.states : r.replies).push_back(j);
  }
  return r;
}

std::string temp_db(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("telearm_station_cli_" + std::to_string(::getpid()) + "_" + name + ".sqlite")).string();
}

}  // namespace

TEST(StationCli, ScriptRepliesToEveryLineAndMovesTheSimulatedArm) {
  const std::string db = temp_db("script");
  const std::string script =
      "{\"type\":\"arm\",\"id\":1}\n"
      "{\"type\":\"joint_target\",\"deg\":[20,80,10,90,0]}\n"
      "not json\n"
      "{\"type\":\"joint_target\",\"deg\":[20,80,10,90]}\n"
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":5}\n"
      "{\"type\":\"estop\",\"t_s\":0.1}\n";
  const auto r = run_command("script --robot sim --state-hz 20 --db " + db, script);
  EXPECT_EQ(r.exit_code, 1) << r.err;  // two bad lines
  EXPECT_NE(r.err.find("6 lines, 2 errors"), std::string::npos) << r.err;
  const ScriptOutput o = parse(r.out);
  ASSERT_EQ(o.replies.size(), 6u) << r.out;
  for (size_t i = 0; i < o.replies.size(); ++i) EXPECT_EQ(o.replies[i]["line"], i + 1);
  EXPECT_EQ(o.replies[0]["id"], 1);
  EXPECT_TRUE(o.replies[0]["ok"].get<bool>());
  EXPECT_FALSE(o.replies[2]["ok"].get<bool>());
  EXPECT_NE(o.replies[2]["error"].get<std::string>().find("not JSON"), std::string::npos);
  EXPECT_NE(o.replies[3]["error"].get<std::string>().find("expected an array of 5"), std::string::npos) << o.replies[3].dump();
  EXPECT_TRUE(o.replies[4]["ok"].get<bool>()) << o.replies[4].dump();
  ASSERT_GT(o.states.size(), 3u);
  const json& last = o.states.back();
  EXPECT_EQ(last["state"], "ESTOP");
  EXPECT_NEAR(last["q_measured_deg"][0].get<double>(), 20, 0.5);
  EXPECT_NEAR(last["q_measured_deg"][1].get<double>(), 80, 0.5);
  std::filesystem::remove(db);
}

TEST(StationCli, ScriptSurvivesEveryBadLineClass) {
  const std::string db = temp_db("bad_lines");
  std::string e_acute;
  for (int i = 0; i < 300; ++i) e_acute += "\xc3\xa9";  // "é": 2 bytes each
  std::string deep = "{\"type\":\"joint_target\",\"deg\":";
  deep.append(100000, '[').append(100000, ']').append("}");
  std::string huge = "{\"type\":\"heartbeat\",\"note\":\"";
  huge.append(2u << 20, 'x').append("\"}");
  // {line, the start of its error (empty: ok)}
  const std::vector<std::pair<std::string, std::string>> lines = {
      {"{\"type\":\"arm\",\"id\":1}", ""},
      {"{\"type\":\"joint_target\",\"deg\":[1e999,80,10,90,0]}", "number out of range"},
      {"{\"type\":\"joint_target\",\"deg\":[NaN,80,10,90,0]}", "not a JSON number"},
      {"{\"type\":\"record\",\"action\":\"start\",\"note\":\"\xff\xfe\xc3\"}", "not UTF-8"},
      {deep, "nested too deep"},
      {huge, "line too long"},
      {"{\"type\":\"heartbeat\",\"t_s\":1e10}", "\"t_s\": expected"},
      {"{\"type\":\"heartbeat\",\"note\":\"" + e_acute, "not JSON"},           // unterminated, quoted in the error
      {"{\"type\":\"joint_target\",\"deg\":\"" + e_acute + "\"}", "joint_target"},  // the station quotes it, cut
      {"{\"type\":\"joint_target\",\"deg\":[-25,85,5,95,10]}", ""},
      {"{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":5}", ""},
  };
  std::string script;
  for (const auto& l : lines) script.append(l.first).append("\n");
  const auto r = run_command("script --robot sim --state-hz 5 --linger-s 0 --db " + db, script);
  EXPECT_EQ(r.exit_code, 1) << r.err;  // errors present, not a crash
  EXPECT_NE(r.err.find("11 lines, 8 errors"), std::string::npos) << r.err;
  // Every output line is JSON (so valid UTF-8), one reply per input line, in order.
  const ScriptOutput o = parse(r.out);
  ASSERT_EQ(o.replies.size(), lines.size()) << r.out.substr(0, 2000);
  for (size_t i = 0; i < lines.size(); ++i) {
    const json& reply = o.replies[i];
    EXPECT_EQ(reply["line"], i + 1);
    const std::string& want = lines[i].second;
    if (want.empty()) {
      EXPECT_TRUE(reply["ok"].get<bool>()) << reply.dump();
      continue;
    }
    EXPECT_FALSE(reply["ok"].get<bool>()) << reply.dump();
    EXPECT_EQ(reply["code"], "bad_message") << reply.dump();
    const std::string error = reply["error"].get<std::string>();
    EXPECT_NE(error.find(want), std::string::npos) << "line " << i + 1 << ": " << error;
    EXPECT_NE(error.find("expected"), std::string::npos) << error;
    EXPECT_LT(error.size(), 600u) << "line " << i + 1 << " quoted whole";
    if (want != "joint_target") {
      EXPECT_EQ(error.rfind("line " + std::to_string(i + 1) + ": ", 0), 0u) << error;
    }
  }
  // The good lines after the bad ones ran: the arm moved there, and the final state is there.
  ASSERT_FALSE(o.states.empty());
  ASSERT_EQ(json::parse(r.out.substr(r.out.rfind('\n', r.out.size() - 2) + 1))["type"], "state");
  const json& last = o.states.back();
  EXPECT_EQ(last["state"], "HOLD") << last.dump();
  const double want_deg[5] = {-25, 85, 5, 95, 10};
  for (size_t j = 0; j < 5; ++j) EXPECT_NEAR(last["q_measured_deg"][j].get<double>(), want_deg[j], 0.5) << "joint " << j;
  std::filesystem::remove(db);
}

TEST(StationCli, ScriptStopsTheStationWhenStdinFails) {
  // A directory as stdin: open succeeds, every read fails (EISDIR), which the stream alone
  // would take for the end of the input.
  const auto dir = std::filesystem::temp_directory_path() / ("telearm_cli_stdin_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string db = temp_db("stdin_error");
  const std::string cmd = std::string(TELEARM_CLI) + " script --robot sim --state-hz 0 --linger-s 0 --db " + db + " <" + dir.string() + " >" +
                          (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status)) << "crashed";
  EXPECT_EQ(WEXITSTATUS(status), 3);
  const std::string err = telearm::testing::slurp(dir / "err");
  EXPECT_NE(err.find("reading stdin failed"), std::string::npos) << err;
  EXPECT_NE(err.find("disarmed"), std::string::npos) << err;
  std::filesystem::remove_all(dir);
  std::filesystem::remove(db);
}

TEST(StationCli, RecordedSessionReplays) {
  const std::string db = temp_db("replay");
  const std::string script =
      "{\"type\":\"arm\"}\n"
      "{\"type\":\"record\",\"action\":\"start\",\"note\":\"cli\"}\n"
      "{\"type\":\"joint_target\",\"deg\":[-25,85,5,95,10]}\n"
      "{\"type\":\"wait_until\",\"settled\":true,\"timeout_s\":5}\n"
      "{\"type\":\"record\",\"action\":\"stop\"}\n";
  const auto rec = run_command("script --robot sim --state-hz 0 --db " + db, script);
  ASSERT_EQ(rec.exit_code, 0) << rec.err << rec.out;
  const auto replay = run_command("replay 1 --robot sim --speed 2 --json --db " + db);
  ASSERT_EQ(replay.exit_code, 0) << replay.err;
  const json s = json::parse(replay.out);
  EXPECT_NEAR(s["q_measured_deg"][0].get<double>(), -25, 0.5);
  EXPECT_NEAR(s["q_measured_deg"][4].get<double>(), 10, 0.5);
  const auto missing = run_command("replay 7 --robot sim --db " + db);
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.err.find("7"), std::string::npos) << missing.err;
  std::filesystem::remove(db);
}

TEST(StationCli, BadOptionsSayWhatWasExpected) {
  auto r = run_command("script --robot bogus --db " + temp_db("bad"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("sim"), std::string::npos) << r.err;  // names the accepted forms
  r = run_command("script --robot sim --rate-hz 5000 --db " + temp_db("bad"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("1..1000"), std::string::npos) << r.err;
  r = run_command("script --robot sim --scene /nonexistent/scene.json --db " + temp_db("bad"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("/nonexistent/scene.json"), std::string::npos) << r.err;
  r = run_command("replay 1 --db /nonexistent/x.sqlite");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("no recording database"), std::string::npos) << r.err;
}
