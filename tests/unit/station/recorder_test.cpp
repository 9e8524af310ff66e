// Recorder: round trip through real SQLite, CSV export, drops counted instead of blocking, and
// a process killed with SIGKILL mid-recording loses at most the last second and never corrupts
// the database.
#include "telearm/station/recorder.hpp"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <thread>

namespace telearm {
namespace {

std::string temp_db(const char* name) {
  const auto p = std::filesystem::temp_directory_path() / (std::string("telearm_") + name + "_" + std::to_string(::getpid()) + ".sqlite");
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(p.string() + suffix);
  return p.string();
}

RecordedSample sample(int k) {
  RecordedSample s;
  s.t_s = 0.01 * k;
  s.mode = k % 3;
  s.dof = 5;
  for (int i = 0; i < 5; ++i) {
    s.q_commanded_rad[static_cast<size_t>(i)] = 0.001 * k + i;
    s.q_measured_rad[static_cast<size_t>(i)] = 0.001 * k - i;
  }
  s.tool_pose = {1.0 * k, 2, 3, 1, 0, 0, 0};
  return s;
}

TEST(Recorder, RoundTripAndCsv) {
  const std::string path = temp_db("roundtrip");
  {
    Recorder rec(path);
    EXPECT_FALSE(rec.record(sample(0)));  // no session yet
    const auto id = rec.begin_session("thesis-5dof", "sim", "test");
    for (int k = 0; k < 500; ++k) ASSERT_TRUE(rec.record(sample(k)));
    rec.record_event(1.0, "estop", "button");
    rec.record_link_stats(1.0, "{\"rtt_ms\":1.5}");
    rec.flush();
    EXPECT_EQ(rec.dropped(), 0u);
    const auto id2 = rec.begin_session("thesis-5dof", "avrsim");
    EXPECT_GT(id2, id);
    rec.record(sample(7));
  }
  const RecordingStore store(path);
  EXPECT_TRUE(store.integrity_ok());
  const auto sessions = store.sessions();
  ASSERT_EQ(sessions.size(), 2u);
  EXPECT_EQ(sessions[0].samples, 500);
  EXPECT_EQ(sessions[0].events, 1);
  EXPECT_EQ(sessions[1].samples, 1);  // written at destruction
  const auto rows = store.samples(sessions[0].id);
  ASSERT_EQ(rows.size(), 500u);
  for (int k = 0; k < 500; ++k) {
    const RecordedSample e = sample(k);
    ASSERT_EQ(rows[static_cast<size_t>(k)].t_s, e.t_s);
    ASSERT_EQ(rows[static_cast<size_t>(k)].q_commanded_rad, e.q_commanded_rad);
    ASSERT_EQ(rows[static_cast<size_t>(k)].q_measured_rad, e.q_measured_rad);
    ASSERT_EQ(rows[static_cast<size_t>(k)].tool_pose, e.tool_pose);
  }
  const std::string csv = store.export_csv(sessions[0].id);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 501);
  EXPECT_EQ(csv.rfind("t_s,mode,q_cmd_0_rad", 0), 0u);
  try {
    store.samples(99);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("expected an id from"), std::string::npos) << e.what();
  }
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(path + suffix);
}

TEST(Recorder, FullQueueDropsAndCountsNeverBlocks) {
  const std::string path = temp_db("drops");
  Recorder rec(path, 4);
  rec.begin_session("m", "sim");
  int accepted = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < 20000; ++k) accepted += rec.record(sample(k));
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  rec.flush();
  EXPECT_EQ(static_cast<std::uint64_t>(accepted) + rec.dropped(), 20000u);
  EXPECT_EQ(rec.written(), static_cast<std::uint64_t>(accepted));
  EXPECT_GT(rec.dropped(), 0u);
  EXPECT_LT(elapsed, 5.0);  // a generous bound: pushing never waits for the disk
}

TEST(Recorder, BadPathGivesAMessage) {
  EXPECT_THROW(Recorder("/nonexistent/dir/rec.sqlite"), std::runtime_error);
  const std::string not_db = temp_db("notdb");
  { std::ofstream(not_db) << "hello"; }
  EXPECT_THROW(RecordingStore{not_db}, std::runtime_error);
}

TEST(Recorder, SigkillLosesAtMostTheLastSecondAndNeverCorrupts) {
  const std::string path = temp_db("kill9");
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // Child: record at 200 Hz until killed.
    Recorder rec(path);
    rec.begin_session("thesis-5dof", "sim", "kill -9 test");
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0;; ++k) {
      RecordedSample s = sample(k);
      s.t_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      rec.record(s);
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  // Parent: let it run, then SIGKILL it mid-recording.
  const auto t0 = std::chrono::steady_clock::now();
  std::this_thread::sleep_for(std::chrono::milliseconds(2500));
  const double killed_at = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  const RecordingStore store(path);
  EXPECT_TRUE(store.integrity_ok());
  const auto sessions = store.sessions();
  ASSERT_EQ(sessions.size(), 1u);
  // The child's clock started a little after ours, so its last t_s is at most killed_at.
  EXPECT_GE(sessions[0].duration_s, killed_at - 1.0) << "lost more than the last second";
  const auto rows = store.samples(sessions[0].id);
  ASSERT_GT(rows.size(), 100u);
  for (size_t i = 1; i < rows.size(); ++i) ASSERT_GE(rows[i].t_s, rows[i - 1].t_s);
}

}  // namespace
}  // namespace telearm
