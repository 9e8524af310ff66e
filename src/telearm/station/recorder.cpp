// Recorder and RecordingStore (see recorder.hpp).
#include "telearm/station/recorder.hpp"

#include <chrono>
#include <cstring>
#include <ctime>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm {
namespace {

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS sessions (
  id INTEGER PRIMARY KEY, started_utc TEXT NOT NULL, model TEXT NOT NULL, robot TEXT NOT NULL, note TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS samples (
  session INTEGER NOT NULL REFERENCES sessions(id), t_s REAL NOT NULL, mode INTEGER NOT NULL,
  dof INTEGER NOT NULL, q_cmd BLOB NOT NULL, q_meas BLOB NOT NULL, tool BLOB NOT NULL);
CREATE INDEX IF NOT EXISTS samples_by_session ON samples(session, t_s);
CREATE TABLE IF NOT EXISTS events (
  session INTEGER NOT NULL REFERENCES sessions(id), t_s REAL NOT NULL, kind TEXT NOT NULL, detail TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS events_by_session ON events(session, t_s);
CREATE TABLE IF NOT EXISTS link_stats (
  session INTEGER NOT NULL REFERENCES sessions(id), t_s REAL NOT NULL, json TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS link_stats_by_session ON link_stats(session, t_s);
)sql";

void exec(sqlite3* db, const char* sql, const std::string& what) {
  char* err = nullptr;
  if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "unknown error";
    sqlite3_free(err);
    throw std::runtime_error(fmt::format("{}: {}", what, msg));
  }
}

sqlite3* open_db(const std::string& path, int flags) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, flags, nullptr) != SQLITE_OK) {
    const std::string msg = db ? sqlite3_errmsg(db) : "out of memory";
    sqlite3_close(db);
    throw std::runtime_error(fmt::format("cannot open recording database '{}': {}", path, msg));
  }
  sqlite3_busy_timeout(db, 2000);
  return db;
}

struct Statement {
  sqlite3_stmt* s = nullptr;
  Statement(sqlite3* db, const char* sql) {
    if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) != SQLITE_OK)
      throw std::runtime_error(fmt::format("SQLite prepare failed: {} ({})", sqlite3_errmsg(db), sql));
  }
  ~Statement() { sqlite3_finalize(s); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
};

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace

Recorder::Recorder(const std::string& path, std::size_t queue_capacity, double commit_period_s)
    : capacity_(std::max<std::size_t>(1, queue_capacity)), commit_period_s_(commit_period_s), ring_(capacity_) {
  db_ = open_db(path, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX);
  try {
    // WAL: readers never block the writer, and a crash mid-transaction leaves the last
    // committed state. synchronous=NORMAL is durable against a process crash (not power loss).
    exec(db_, "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;", "enabling WAL");
    exec(db_, kSchema, fmt::format("creating the schema in '{}'", path));
  } catch (...) {
    sqlite3_close(db_);
    throw;
  }
  writer_ = std::thread([this] { writer_loop(); });
}

Recorder::~Recorder() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (writer_.joinable()) writer_.join();
  sqlite3_close(db_);
}

std::int64_t Recorder::begin_session(const std::string& model, const std::string& robot, const std::string& note) {
  flush();  // samples of the previous session first
  Statement st(db_, "INSERT INTO sessions(started_utc, model, robot, note) VALUES(?, ?, ?, ?)");
  const std::string now = utc_now();
  sqlite3_bind_text(st.s, 1, now.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(st.s, 2, model.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(st.s, 3, robot.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(st.s, 4, note.c_str(), -1, SQLITE_TRANSIENT);
  if (sqlite3_step(st.s) != SQLITE_DONE) throw std::runtime_error(fmt::format("starting a session failed: {}", sqlite3_errmsg(db_)));
  session_ = sqlite3_last_insert_rowid(db_);
  return session_;
}

bool Recorder::push(Item&& item) noexcept {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (queue_.size() >= capacity_ && item.kind != Item::Kind::flush) {
      ++dropped_;
      return false;
    }
    queue_.push_back(std::move(item));
  }
  wake_.notify_one();
  return true;
}

bool Recorder::record(const RecordedSample& s) noexcept {
  if (session_ == 0) return false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (ring_count_ >= ring_.size()) {
      ++dropped_;
      return false;
    }
    ring_[(ring_head_ + ring_count_) % ring_.size()] = Sample{session_, s};
    ++ring_count_;
  }
  wake_.notify_one();
  return true;
}

bool Recorder::record_event(double t_s, const std::string& kind, const std::string& detail) noexcept {
  if (session_ == 0) return false;
  try {
    RecordedSample s;
    s.t_s = t_s;
    return push(Item{Item::Kind::event, session_, s, kind, detail});
  } catch (...) {
    ++dropped_;
    return false;
  }
}

bool Recorder::record_link_stats(double t_s, const std::string& json) noexcept {
  if (session_ == 0) return false;
  try {
    RecordedSample s;
    s.t_s = t_s;
    return push(Item{Item::Kind::link_stats, session_, s, json, {}});
  } catch (...) {
    ++dropped_;
    return false;
  }
}

void Recorder::flush() {
  std::unique_lock<std::mutex> lock(mutex_);
  const std::uint64_t ticket = ++flush_requested_;
  queue_.push_back(Item{Item::Kind::flush, 0, {}, {}, {}});
  wake_.notify_one();
  flushed_.wait(lock, [&] { return flush_done_ >= ticket; });
}

void Recorder::writer_loop() {
  Statement ins_sample(db_, "INSERT INTO samples(session, t_s, mode, dof, q_cmd, q_meas, tool) VALUES(?, ?, ?, ?, ?, ?, ?)");
  Statement ins_event(db_, "INSERT INTO events(session, t_s, kind, detail) VALUES(?, ?, ?, ?)");
  Statement ins_stats(db_, "INSERT INTO link_stats(session, t_s, json) VALUES(?, ?, ?)");
  bool in_tx = false;
  auto tx_started = std::chrono::steady_clock::now();
  auto begin = [&] {
    if (in_tx) return;
    sqlite3_exec(db_, "BEGIN", nullptr, nullptr, nullptr);
    in_tx = true;
    tx_started = std::chrono::steady_clock::now();
  };
  auto commit = [&] {
    if (in_tx) sqlite3_exec(db_, "COMMIT", nullptr, nullptr, nullptr);
    in_tx = false;
  };
  std::vector<Sample> samples;  // the writer's copy of the ring, allocated once
  samples.reserve(ring_.size());
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    wake_.wait_for(lock, std::chrono::duration<double>(commit_period_s_), [&] { return stop_ || !queue_.empty() || ring_count_ > 0; });
    std::deque<Item> batch;
    batch.swap(queue_);
    // Every sample recorded before a flush mark in `batch` is in the ring now: a flush still
    // waits for everything queued before it.
    samples.clear();
    for (; ring_count_ > 0; --ring_count_, ring_head_ = (ring_head_ + 1) % ring_.size()) samples.push_back(ring_[ring_head_]);
    const bool stopping = stop_;
    lock.unlock();
    std::uint64_t flushes = 0;
    for (const Sample& smp : samples) {
      begin();
      sqlite3_stmt* st = ins_sample.s;
      const RecordedSample& s = smp.sample;
      const int bytes = s.dof * static_cast<int>(sizeof(double));
      sqlite3_bind_int64(st, 1, smp.session);
      sqlite3_bind_double(st, 2, s.t_s);
      sqlite3_bind_int(st, 3, s.mode);
      sqlite3_bind_int(st, 4, s.dof);
      sqlite3_bind_blob(st, 5, s.q_commanded_rad.data(), bytes, SQLITE_TRANSIENT);
      sqlite3_bind_blob(st, 6, s.q_measured_rad.data(), bytes, SQLITE_TRANSIENT);
      sqlite3_bind_blob(st, 7, s.tool_pose.data(), static_cast<int>(sizeof s.tool_pose), SQLITE_TRANSIENT);
      if (sqlite3_step(st) == SQLITE_DONE) ++written_;
      else ++dropped_;
      sqlite3_reset(st);
    }
    for (Item& it : batch) {
      if (it.kind == Item::Kind::flush) {
        ++flushes;
        continue;
      }
      begin();
      sqlite3_stmt* st = nullptr;
      if (it.kind == Item::Kind::event) {
        st = ins_event.s;
        sqlite3_bind_int64(st, 1, it.session);
        sqlite3_bind_double(st, 2, it.sample.t_s);
        sqlite3_bind_text(st, 3, it.a.c_str(), -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(st, 4, it.b.c_str(), -1, SQLITE_TRANSIENT);
      } else {
        st = ins_stats.s;
        sqlite3_bind_int64(st, 1, it.session);
        sqlite3_bind_double(st, 2, it.sample.t_s);
        sqlite3_bind_text(st, 3, it.a.c_str(), -1, SQLITE_TRANSIENT);
      }
      if (sqlite3_step(st) == SQLITE_DONE) ++written_;
      else ++dropped_;
      sqlite3_reset(st);
    }
    const bool due = in_tx && std::chrono::duration<double>(std::chrono::steady_clock::now() - tx_started).count() >= commit_period_s_;
    if (due || flushes || stopping) commit();
    lock.lock();
    if (flushes) {
      flush_done_ += flushes;
      flushed_.notify_all();
    }
    if (stopping && queue_.empty() && ring_count_ == 0) break;
  }
  lock.unlock();
  commit();
}

RecordingStore::RecordingStore(const std::string& path) {
  db_ = open_db(path, SQLITE_OPEN_READONLY);
  try {
    Statement st(db_, "SELECT count(*) FROM sessions");
  } catch (const std::exception&) {
    sqlite3_close(db_);
    throw std::runtime_error(fmt::format("'{}' is not a telearm recording (no sessions table)", path));
  }
}

RecordingStore::~RecordingStore() { sqlite3_close(db_); }

std::vector<SessionInfo> RecordingStore::sessions() const {
  Statement st(db_,
               "SELECT s.id, s.started_utc, s.model, s.robot, s.note,"
               " (SELECT count(*) FROM samples WHERE session = s.id),"
               " (SELECT count(*) FROM events WHERE session = s.id),"
               " (SELECT coalesce(max(t_s), 0) FROM samples WHERE session = s.id)"
               " FROM sessions s ORDER BY s.id");
  std::vector<SessionInfo> out;
  while (sqlite3_step(st.s) == SQLITE_ROW) {
    SessionInfo i;
    i.id = sqlite3_column_int64(st.s, 0);
    i.started_utc = reinterpret_cast<const char*>(sqlite3_column_text(st.s, 1));
    i.model = reinterpret_cast<const char*>(sqlite3_column_text(st.s, 2));
    i.robot = reinterpret_cast<const char*>(sqlite3_column_text(st.s, 3));
    i.note = reinterpret_cast<const char*>(sqlite3_column_text(st.s, 4));
    i.samples = sqlite3_column_int64(st.s, 5);
    i.events = sqlite3_column_int64(st.s, 6);
    i.duration_s = sqlite3_column_double(st.s, 7);
    out.push_back(std::move(i));
  }
  return out;
}

std::vector<RecordedSample> RecordingStore::samples(std::int64_t session) const {
  {
    Statement chk(db_, "SELECT count(*) FROM sessions WHERE id = ?");
    sqlite3_bind_int64(chk.s, 1, session);
    if (sqlite3_step(chk.s) != SQLITE_ROW || sqlite3_column_int64(chk.s, 0) == 0) {
      const auto all = sessions();
      throw std::invalid_argument(all.empty() ? fmt::format("no session {}: the recording has no sessions", session)
                                              : fmt::format("no session {}: expected an id from {} to {}", session, all.front().id, all.back().id));
    }
  }
  Statement st(db_, "SELECT t_s, mode, dof, q_cmd, q_meas, tool FROM samples WHERE session = ? ORDER BY rowid");
  sqlite3_bind_int64(st.s, 1, session);
  std::vector<RecordedSample> out;
  while (sqlite3_step(st.s) == SQLITE_ROW) {
    RecordedSample s;
    s.t_s = sqlite3_column_double(st.s, 0);
    s.mode = sqlite3_column_int(st.s, 1);
    s.dof = std::min(sqlite3_column_int(st.s, 2), kRecorderMaxDof);
    const size_t bytes = static_cast<size_t>(s.dof) * sizeof(double);
    if (static_cast<size_t>(sqlite3_column_bytes(st.s, 3)) >= bytes) std::memcpy(s.q_commanded_rad.data(), sqlite3_column_blob(st.s, 3), bytes);
    if (static_cast<size_t>(sqlite3_column_bytes(st.s, 4)) >= bytes) std::memcpy(s.q_measured_rad.data(), sqlite3_column_blob(st.s, 4), bytes);
    if (static_cast<size_t>(sqlite3_column_bytes(st.s, 5)) >= sizeof s.tool_pose) std::memcpy(s.tool_pose.data(), sqlite3_column_blob(st.s, 5), sizeof s.tool_pose);
    out.push_back(s);
  }
  return out;
}

std::string RecordingStore::export_csv(std::int64_t session) const {
  const auto rows = samples(session);
  const int dof = rows.empty() ? 0 : rows.front().dof;
  std::string out = "t_s,mode";
  for (int i = 0; i < dof; ++i) out += fmt::format(",q_cmd_{}_rad", i);
  for (int i = 0; i < dof; ++i) out += fmt::format(",q_meas_{}_rad", i);
  out += ",x_mm,y_mm,z_mm,qw,qx,qy,qz\n";
  for (const RecordedSample& s : rows) {
    out += fmt::format("{},{}", s.t_s, s.mode);
    for (int i = 0; i < dof; ++i) out += fmt::format(",{}", s.q_commanded_rad[static_cast<size_t>(i)]);
    for (int i = 0; i < dof; ++i) out += fmt::format(",{}", s.q_measured_rad[static_cast<size_t>(i)]);
    for (double v : s.tool_pose) out += fmt::format(",{}", v);
    out += '\n';
  }
  return out;
}

bool RecordingStore::integrity_ok() const {
  Statement st(db_, "PRAGMA integrity_check");
  return sqlite3_step(st.s) == SQLITE_ROW && std::strcmp(reinterpret_cast<const char*>(sqlite3_column_text(st.s, 0)), "ok") == 0;
}

}  // namespace telearm
