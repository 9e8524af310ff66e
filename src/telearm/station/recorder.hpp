// Recorder: one SQLite database (WAL) holding every recorded session — samples at the control
// rate, events, link statistics — written by its own thread from a bounded queue, so the control
// loop never blocks on the disk (a full queue drops the sample and counts it). Transactions are
// committed every `commit_period_s` (default 0.25 s): a process killed with SIGKILL loses at most
// that much, and WAL keeps the file consistent.
#pragma once

#include <sqlite3.h>

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace telearm {

constexpr int kRecorderMaxDof = 8;

/// One control-cycle sample. Plain data, copied into the queue.
struct RecordedSample {
  double t_s = 0;  // seconds since the session started
  int mode = 0;
  int dof = 0;
  std::array<double, kRecorderMaxDof> q_commanded_rad{};
  std::array<double, kRecorderMaxDof> q_measured_rad{};
  std::array<double, 7> tool_pose{};  // x, y, z mm, qw, qx, qy, qz
};

struct SessionInfo {
  std::int64_t id = 0;
  std::string started_utc, model, robot, note;
  std::int64_t samples = 0, events = 0;
  double duration_s = 0;
};

/// Owns the database connection of the writer thread. Throws std::runtime_error with the path
/// and SQLite's message when the database cannot be opened or created.
class Recorder {
 public:
  explicit Recorder(const std::string& path, std::size_t queue_capacity = 8192, double commit_period_s = 0.25);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  /// Starts a new session (ends the previous one); returns its id.
  std::int64_t begin_session(const std::string& model, const std::string& robot, const std::string& note = "");
  /// Never blocks on I/O and never allocates (a ring preallocated for queue_capacity samples:
  /// the control loop calls it); false (and counted) when the ring is full.
  bool record(const RecordedSample& s) noexcept;
  bool record_event(double t_s, const std::string& kind, const std::string& detail) noexcept;
  bool record_link_stats(double t_s, const std::string& json) noexcept;
  /// Waits until everything queued so far is committed.
  void flush();

  std::uint64_t dropped() const noexcept { return dropped_.load(); }
  std::uint64_t written() const noexcept { return written_.load(); }

 private:
  struct Item {
    enum class Kind { event, link_stats, flush } kind;  // samples have their own ring
    std::int64_t session;
    RecordedSample sample;
    std::string a, b;
  };
  bool push(Item&& item) noexcept;
  struct Sample {
    std::int64_t session = 0;
    RecordedSample sample;
  };
  void writer_loop();

  sqlite3* db_ = nullptr;
  std::size_t capacity_;
  double commit_period_s_;
  std::mutex mutex_;
  std::condition_variable wake_, flushed_;
  std::deque<Item> queue_;             // events, link statistics, flush marks (allocate: not the loop)
  std::vector<Sample> ring_;           // samples: capacity_ slots, allocated once
  std::size_t ring_head_ = 0, ring_count_ = 0;
  bool stop_ = false;
  std::uint64_t flush_requested_ = 0, flush_done_ = 0;
  std::atomic<std::int64_t> session_{0};
  std::atomic<std::uint64_t> dropped_{0}, written_{0};
  std::thread writer_;
};

/// Read side (its own connection; safe while a Recorder writes).
class RecordingStore {
 public:
  explicit RecordingStore(const std::string& path);  // throws if missing or not a recording
  ~RecordingStore();
  RecordingStore(const RecordingStore&) = delete;
  RecordingStore& operator=(const RecordingStore&) = delete;

  std::vector<SessionInfo> sessions() const;
  /// Throws std::invalid_argument naming the id and the known ids range when it does not exist.
  std::vector<RecordedSample> samples(std::int64_t session) const;
  /// CSV: t_s, mode, q_cmd_0.., q_meas_0.., x_mm, y_mm, z_mm, qw, qx, qy, qz
  std::string export_csv(std::int64_t session) const;
  /// PRAGMA integrity_check == "ok".
  bool integrity_ok() const;

 private:
  sqlite3* db_ = nullptr;
};

}  // namespace telearm
