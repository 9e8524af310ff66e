// `telearm sessions` / `telearm export`: against a recording made with the real Recorder.
#include "run_command.hpp"

#include "telearm/station/recorder.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>

namespace telearm {
namespace {

TEST(RecordingCli, ListsAndExportsSessions) {
  const std::string db = (std::filesystem::temp_directory_path() / ("telearm_cli_rec_" + std::to_string(::getpid()) + ".sqlite")).string();
  {
    Recorder rec(db);
    rec.begin_session("thesis-5dof", "sim", "cli test");
    for (int k = 0; k < 10; ++k) {
      RecordedSample s;
      s.t_s = 0.01 * k;
      s.dof = 5;
      rec.record(s);
    }
  }
  const auto list = testing::run_command("sessions --json --db " + db);
  ASSERT_EQ(list.exit_code, 0) << list.err;
  const auto j = nlohmann::json::parse(list.out);
  ASSERT_EQ(j.size(), 1u);
  EXPECT_EQ(j[0]["samples"], 10);
  EXPECT_EQ(j[0]["note"], "cli test");
  const auto csv = testing::run_command("export 1 --csv --db " + db);
  ASSERT_EQ(csv.exit_code, 0) << csv.err;
  EXPECT_EQ(std::count(csv.out.begin(), csv.out.end(), '\n'), 11);
  const auto missing = testing::run_command("export 7 --csv --db " + db);
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.err.find("no session 7"), std::string::npos) << missing.err;
  const auto nodb = testing::run_command("sessions --db /nonexistent/x.sqlite");
  EXPECT_NE(nodb.exit_code, 0);
  EXPECT_NE(nodb.err.find("cannot open recording database"), std::string::npos) << nodb.err;
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(db + suffix);
}

}  // namespace
}  // namespace telearm
