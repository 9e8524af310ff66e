// bus_leader.cpp — the bus-servo leader arm (see bus_leader.hpp).
#include "telearm/input/bus_leader.hpp"

#include "telearm/bus/bus_client.hpp"
#include "telearm/link/serial_transport.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <fstream>
#include <map>
#include <mutex>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace telearm::input {

namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;
using namespace std::chrono_literals;

constexpr double kTwoPi = 2.0 * std::numbers::pi;
// LeRobot's resolution for degrees: the model's 4096 ticks minus one (its max_res).
constexpr double kLerobotTicksPerTurn = 4095.0;
constexpr double kTicksPerTurn = 4096.0;
// The station's default jaw travel, servo 30 (closed) .. 150 (open) deg about tick 2048.
constexpr double kDefaultGripperClosedTicks = 2048.0 + (30.0 - 90.0) * kTicksPerTurn / 360.0;
constexpr double kDefaultGripperOpenTicks = 2048.0 + (150.0 - 90.0) * kTicksPerTurn / 360.0;
constexpr auto kReopenEvery = 200ms;

const char* const kFields[] = {"id", "drive_mode", "homing_offset", "range_min", "range_max"};

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw std::invalid_argument(where + ": " + what);
}

// `key` of `m` as an integer lo..hi, else a message naming the field, the range and what came.
int integer(const json& m, const char* key, const std::string& where, long lo, long hi) {
  const std::string range = std::to_string(lo) + ".." + std::to_string(hi);
  if (!m.contains(key)) fail(where, std::string("missing field '") + key + "' (expected an integer " + range + ")");
  const json& v = m[key];
  if (!v.is_number_integer()) fail(where, std::string("field '") + key + "' must be an integer " + range + ", got " + v.dump());
  const long x = v.is_number_unsigned() ? static_cast<long>(std::min<std::uint64_t>(v.get<std::uint64_t>(), 1ul << 40)) : v.get<long>();
  if (x < lo || x > hi) fail(where, std::string("field '") + key + "' must be an integer " + range + ", got " + std::to_string(x));
  return static_cast<int>(x);
}

std::string join(const std::vector<std::string>& parts, const char* sep = ", ") {
  std::string out;
  for (const auto& p : parts) {
    if (!out.empty()) out += sep;
    out += p;
  }
  return out;
}

std::string id_list(const std::vector<std::uint8_t>& ids) {
  std::vector<std::string> parts;
  for (auto id : ids) parts.push_back(std::to_string(id));
  return join(parts);
}

}  // namespace

// ---- calibration ------------------------------------------------------------------------------

const LeaderMotor* LeaderCalibration::find(int id) const {
  for (const auto& m : motors)
    if (m.id == id) return &m;
  return nullptr;
}

LeaderCalibration parse_leader_calibration(const json& doc, const std::string& source) {
  if (!doc.is_object() || doc.empty())
    fail(source, std::string("expected a LeRobot calibration: a JSON object of motors, e.g. {\"shoulder_pan\": {\"id\": 1, "
                             "\"drive_mode\": 0, \"homing_offset\": 0, \"range_min\": 800, \"range_max\": 3300}}; got ") +
                     (doc.is_object() ? "an empty object" : doc.type_name()));
  LeaderCalibration out;
  out.source = source;
  std::map<int, std::string> by_id;
  for (const auto& [name, m] : doc.items()) {
    const std::string w = source + ": motor '" + name + "'";
    if (!m.is_object()) fail(w, "expected an object with id, drive_mode, homing_offset, range_min, range_max; got " + m.dump());
    for (const auto& item : m.items())
      if (std::none_of(std::begin(kFields), std::end(kFields), [&](const char* f) { return item.key() == f; }))
        fail(w, "unknown field '" + item.key() + "' (expected id, drive_mode, homing_offset, range_min, range_max)");
    LeaderMotor mo;
    mo.name = name;
    mo.id = integer(m, "id", w, 0, 253);
    if (m.contains("drive_mode") && m["drive_mode"].is_number_integer() && m["drive_mode"].get<long>() != 0 &&
        m["drive_mode"].get<long>() != 1)
      fail(w, "field 'drive_mode' must be 0 (normal) or 1 (reversed), got " + m["drive_mode"].dump());
    mo.drive_mode = integer(m, "drive_mode", w, 0, 1);
    // Feetech's Homing_Offset is +-2047 (sign-magnitude), Dynamixel's +-1044479: take either.
    mo.homing_offset = integer(m, "homing_offset", w, -1044479, 1044479);
    mo.range_min = integer(m, "range_min", w, 0, 4095);
    mo.range_max = integer(m, "range_max", w, 0, 4095);
    if (mo.range_min >= mo.range_max)
      fail(w, "range_min (" + std::to_string(mo.range_min) + ") must be below range_max (" + std::to_string(mo.range_max) + ")");
    if (const auto [it, fresh] = by_id.emplace(mo.id, name); !fresh)
      fail(w, "field 'id': " + std::to_string(mo.id) + " is also the id of motor '" + it->second + "' (each motor needs its own id)");
    out.motors.push_back(mo);
  }
  std::sort(out.motors.begin(), out.motors.end(), [](const LeaderMotor& a, const LeaderMotor& b) { return a.id < b.id; });
  return out;
}

LeaderCalibration load_leader_calibration(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(path + ": cannot open the leader calibration (expected a LeRobot calibration JSON file)");
  json doc;
  try {
    doc = json::parse(in);
  } catch (const json::exception& e) {
    throw std::invalid_argument(path + ": not JSON (expected a LeRobot calibration): " + e.what());
  }
  return parse_leader_calibration(doc, path);
}

double leader_joint_rad(const LeaderMotor& m, double ticks) noexcept {
  const double mid = 0.5 * (m.range_min + m.range_max);
  const double dir = m.drive_mode ? -1.0 : 1.0;
  return dir * (ticks - mid) * kTwoPi / kLerobotTicksPerTurn;
}

double leader_gripper_open(const LeaderMotor& m, double ticks) noexcept {
  const double x = std::clamp((ticks - m.range_min) / static_cast<double>(m.range_max - m.range_min), 0.0, 1.0);
  return m.drive_mode ? 1.0 - x : x;
}

double default_joint_rad(double ticks) noexcept { return (ticks - 2048.0) * kTwoPi / kTicksPerTurn; }

double default_gripper_open(double ticks) noexcept {
  return std::clamp((ticks - kDefaultGripperClosedTicks) / (kDefaultGripperOpenTicks - kDefaultGripperClosedTicks), 0.0, 1.0);
}

// ---- options ----------------------------------------------------------------------------------

void validate(const BusLeaderOptions& o) {
  const std::string w = "bus leader: ";
  if (o.ids.empty()) throw std::invalid_argument(w + "no servo ids (expected e.g. 1,2,3,4,5,6)");
  const int max_id = o.protocol == bus::Protocol::feetech ? bus::feetech::kMaxId : bus::dynamixel::kMaxId;
  for (std::size_t i = 0; i < o.ids.size(); ++i) {
    if (o.ids[i] > max_id)
      throw std::invalid_argument(w + "servo id " + std::to_string(o.ids[i]) + " (expected 0.." + std::to_string(max_id) + " for " +
                                  std::string(bus::protocol_name(o.protocol)) + ")");
    for (std::size_t j = 0; j < i; ++j)
      if (o.ids[j] == o.ids[i]) throw std::invalid_argument(w + "servo id " + std::to_string(o.ids[i]) + " given twice");
  }
  if (o.joints < 0 || o.joints > kMaxDof)
    throw std::invalid_argument(w + std::to_string(o.joints) + " joints (expected 0.." + std::to_string(kMaxDof) + ")");
  const std::size_t want = static_cast<std::size_t>(o.joints) + (o.has_gripper ? 1u : 0u);
  if (want == 0) throw std::invalid_argument(w + "no joints and no gripper (expected at least one servo to read)");
  if (o.ids.size() != want)
    throw std::invalid_argument(w + std::to_string(o.ids.size()) + " servo ids (" + id_list(o.ids) + ") for " +
                                std::to_string(o.joints) + " joints" + (o.has_gripper ? " and a gripper" : "") + " (expected " +
                                std::to_string(want) + ")");
  if (!(o.rate_hz >= 100 && o.rate_hz <= 1000))
    throw std::invalid_argument(w + "rate " + (std::ostringstream() << o.rate_hz).str() + " Hz (expected 100..1000: the station follows a leader at >= 100 Hz)");
  if (o.reply_timeout <= 0ms) throw std::invalid_argument(w + "reply timeout must be > 0 ms");
  if (o.max_retries < 0 || o.max_retries > 5)
    throw std::invalid_argument(w + "max retries " + std::to_string(o.max_retries) + " (expected 0..5)");
  if (o.calibration) {
    const LeaderCalibration& c = *o.calibration;
    std::vector<std::string> missing;
    for (auto id : o.ids)
      if (!c.find(id)) missing.push_back(std::to_string(id));
    if (!missing.empty()) {
      std::vector<std::string> have;
      for (const auto& m : c.motors) have.push_back("'" + m.name + "' (id " + std::to_string(m.id) + ")");
      throw std::invalid_argument(w + c.source + " has no motor for servo id" + (missing.size() > 1 ? "s " : " ") + join(missing) +
                                  " (expected one per id " + id_list(o.ids) + "; it has " + join(have) + ")");
    }
    if (o.has_gripper)
      for (const auto& m : c.motors)
        if (m.name == "gripper" && m.id != o.ids.back())
          throw std::invalid_argument(w + c.source + ": motor 'gripper' has id " + std::to_string(m.id) +
                                      ", but the gripper is the last id, " + std::to_string(o.ids.back()) +
                                      " (expected the gripper's id last in the ids)");
  }
}

// ---- the device -------------------------------------------------------------------------------

struct BusLeader::Impl {
  struct Servo {
    std::uint8_t id = 0;
    const bus::ModelInfo* model = nullptr;
    const LeaderMotor* cal = nullptr;  // null: the default map
    double shift_ticks = 0;            // calibration-frame ticks = register ticks + shift
    std::string label;                 // "servo id 3 ('elbow_flex', joint 3)"
  };

  Impl(link::TransportFactory open, std::string port, BusLeaderOptions options)
      : open_(std::move(open)), port_(std::move(port)), o_(std::move(options)) {
    validate(o_);
    for (std::size_t i = 0; i < o_.ids.size(); ++i) {
      Servo s;
      s.id = o_.ids[i];
      if (o_.calibration) s.cal = o_.calibration->find(s.id);
      const bool gripper = o_.has_gripper && i + 1 == o_.ids.size();
      s.label = "servo id " + std::to_string(s.id) + " (" + (s.cal ? "'" + s.cal->name + "', " : std::string()) +
                (gripper ? std::string("gripper") : "joint " + std::to_string(i + 1)) + ")";
      servos_.push_back(s);
    }
  }

  std::string describe() const {
    std::string d = "bus-servo leader on " + port_ + " (" + std::string(bus::protocol_name(o_.protocol)) + ", ";
    {
      std::lock_guard lock(stats_mu_);
      if (!model_name_.empty()) d += std::to_string(servos_.size()) + " x " + model_name_ + ", ";
    }
    d += "ids " + id_list(o_.ids) + ", " + std::to_string(o_.joints) + " joints" + (o_.has_gripper ? " + gripper" : "") + ", " +
         (o_.calibration ? "calibration " + o_.calibration->source : std::string("default calibration")) + ", torque off)";
    return d;
  }

  void close_bus() {
    client_.reset();
    if (transport_) {
      try {
        transport_->close();
      } catch (const std::exception&) {
      }
      transport_.reset();
    }
  }

  // Opens the bus and sets up every servo (PING, torque off, homing offsets): "" when all is
  // well, else what is wrong, naming the servos. PING is retried until `deadline`.
  std::string open_and_check(Clock::time_point deadline) {
    close_bus();
    try {
      transport_ = open_();
    } catch (const std::exception& e) {
      return "cannot open " + port_ + ": " + e.what();
    }
    bus::BusClientOptions co;
    co.protocol = o_.protocol;
    co.reply_timeout = o_.reply_timeout;
    co.max_retries = o_.max_retries;
    client_ = std::make_unique<bus::BusClient>(*transport_, co);
    try {
      return check_servos(deadline);
    } catch (const link::TransportError& e) {
      return e.what();
    }
  }

  std::string check_servos(Clock::time_point deadline) {
    // 1. Every id answers PING (retried: servos powering up, an emulator whose pty just opened).
    std::vector<std::string> missing, answered;
    std::vector<std::uint16_t> numbers(servos_.size());
    for (;;) {
      missing.clear();
      answered.clear();
      for (std::size_t i = 0; i < servos_.size(); ++i) {
        const bus::ServoReply r = client_->ping(servos_[i].id);
        if (r.value) {
          numbers[i] = static_cast<std::uint16_t>(*r.value);
          answered.push_back(std::to_string(servos_[i].id));
        } else {
          missing.push_back(servos_[i].label + ": " + r.detail);
        }
      }
      if (missing.empty() || Clock::now() + 100ms >= deadline) break;
      std::this_thread::sleep_for(100ms);
    }
    if (!missing.empty())
      return std::to_string(missing.size()) + " of " + std::to_string(servos_.size()) + " servos did not answer PING (expected ids " +
             id_list(o_.ids) + "; answered: " + (answered.empty() ? std::string("none") : join(answered)) + "): " + join(missing, "; ");
    // 2. Models telearm has a control table for, all with the registers at the same addresses
    // (one SYNC_READ reads them all).
    for (std::size_t i = 0; i < servos_.size(); ++i) {
      const bus::ModelInfo* m = bus::find_model(o_.protocol, numbers[i]);
      if (!m) {
        std::vector<std::string> known;
        for (const auto& k : bus::all_models())
          if (k.protocol == o_.protocol) known.push_back(std::string(k.name) + " (" + std::to_string(k.model_number) + ")");
        return servos_[i].label + " is model number " + std::to_string(numbers[i]) + ", which telearm has no control table for (expected " +
               join(known) + ")";
      }
      servos_[i].model = m;
    }
    const bus::ModelInfo& first = *servos_[0].model;
    for (const char* name : {"Present_Position", "Torque_Enable", "Homing_Offset"}) {
      const bus::Register& r0 = first.require(name);
      for (const auto& s : servos_) {
        const bus::Register& r = s.model->require(name);
        if (r.address != r0.address || r.size != r0.size)
          return s.label + " (" + std::string(s.model->name) + ") keeps " + name + " at address " + std::to_string(r.address) +
                 ", servo id " + std::to_string(servos_[0].id) + " (" + std::string(first.name) + ") at " + std::to_string(r0.address) +
                 " (expected one register layout for the whole arm)";
      }
    }
    // 3. Torque off: a leader is moved by hand.
    for (const auto& s : servos_) {
      const bus::Register& r = s.model->require("Torque_Enable");
      // Retried until the start's deadline, as the pings are: a busy bus (or machine) may lose
      // a status packet, which must not cost the whole start.
      bus::ServoReply rep;
      bool applied = false;
      do {
        rep = client_->write(s.id, r.address, r.size, 0);
        applied = rep.ok() || (rep.failure == bus::Failure::error_bits &&
                               (o_.protocol == bus::Protocol::feetech ||
                                bus::dynamixel::error_number(rep.error) == bus::dynamixel::ErrorNumber::none));
      } while (!applied && Clock::now() < deadline);
      if (!applied) return s.label + ": writing Torque_Enable = 0 failed (" + rep.detail + ")";
    }
    // 4. Each servo's Homing_Offset: the calibration's ticks are in the frame of a servo holding
    // the file's homing_offset; reading in that frame needs no EEPROM write on the leader.
    // Feetech: Present = Actual - Offset; Dynamixel: Present = Actual + Offset.
    const bool feetech = o_.protocol == bus::Protocol::feetech;
    for (auto& s : servos_) {
      const bus::Register& r = s.model->require("Homing_Offset");
      bus::ServoReply rep;
      do rep = client_->read(s.id, r.address, r.size);
      while (!rep.value && Clock::now() < deadline);
      if (!rep.value) return s.label + ": reading Homing_Offset failed (" + rep.detail + ")";
      const auto servo_offset = static_cast<double>(bus::decode_register(r, *rep.value));
      const double file_offset = s.cal ? s.cal->homing_offset : servo_offset;
      s.shift_ticks = feetech ? servo_offset - file_offset : file_offset - servo_offset;
    }
    {
      std::lock_guard lock(stats_mu_);
      model_name_ = std::string(first.name);
    }
    return {};
  }

  void start(Sink& sink) {
    if (thread_.joinable()) throw std::runtime_error(describe() + ": already started");
    const std::string why = open_and_check(Clock::now() + o_.start_timeout);
    if (!why.empty()) {
      close_bus();
      {
        std::lock_guard lock(stats_mu_);
        stats_.last_error = why;
      }
      throw std::runtime_error("bus leader on " + port_ + ": " + why);
    }
    {
      std::lock_guard lock(stats_mu_);
      stats_.connected = true;
    }
    sink_ = &sink;
    stop_ = false;
    thread_ = std::thread([this] { run(); });
  }

  void stop() noexcept {
    {
      std::lock_guard lock(wake_mu_);
      stop_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
    close_bus();
    std::lock_guard lock(stats_mu_);
    stats_.connected = false;
  }

  DeviceStats stats() const {
    std::lock_guard lock(stats_mu_);
    return stats_;
  }

  void error(const std::string& what) {
    {
      std::lock_guard lock(stats_mu_);
      ++stats_.errors;
      stats_.last_error = what;
    }
    sink_->device_error(what);
  }

  // Waits until `t` or stop(); true when stopped.
  bool wait_until(Clock::time_point t) {
    std::unique_lock lock(wake_mu_);
    return wake_.wait_until(lock, t, [&] { return stop_.load(); });
  }

  // One SYNC_READ; a whole sample or a device_error naming every servo missing from it.
  void cycle() {
    const bus::Register& present = servos_[0].model->require("Present_Position");
    std::array<std::uint8_t, kMaxDof + 1> ids{};
    for (std::size_t i = 0; i < servos_.size(); ++i) ids[i] = servos_[i].id;
    const auto replies = client_->sync_read(present.address, present.size, std::span<const std::uint8_t>(ids.data(), servos_.size()));
    std::vector<std::string> missing;
    for (std::size_t i = 0; i < servos_.size(); ++i)
      if (!replies[i].value) missing.push_back(servos_[i].label + ": " + replies[i].detail);
    if (!missing.empty()) {
      error("bus leader on " + port_ + ": " + std::to_string(missing.size()) + " of " + std::to_string(servos_.size()) +
            " servos missing from the Present_Position SYNC_READ, sample dropped (expected every id to answer): " + join(missing, "; "));
      return;
    }
    JointSample s;
    s.count = o_.joints;
    s.has_gripper = o_.has_gripper;
    const bool feetech = o_.protocol == bus::Protocol::feetech;
    for (std::size_t i = 0; i < servos_.size(); ++i) {
      const Servo& sv = servos_[i];
      double ticks = static_cast<double>(bus::decode_register(present, *replies[i].value)) + sv.shift_ticks;
      // Feetech reads single-turn (0..4095): the reading a whole turn away from the middle of the
      // calibrated range (or from 2048) is the same position; take the one nearest it.
      const double centre = sv.cal ? 0.5 * (sv.cal->range_min + sv.cal->range_max) : 2048.0;
      if (feetech) ticks += kTicksPerTurn * std::round((centre - ticks) / kTicksPerTurn);
      const bool gripper = o_.has_gripper && i + 1 == servos_.size();
      if (gripper) s.gripper_open = sv.cal ? leader_gripper_open(*sv.cal, ticks) : default_gripper_open(ticks);
      else s.q[i] = sv.cal ? leader_joint_rad(*sv.cal, ticks) : default_joint_rad(ticks);
    }
    s.device_seq = ++seq_;
    {
      std::lock_guard lock(stats_mu_);
      ++stats_.samples;
    }
    sink_->joints(s);
  }

  void run() {
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / o_.rate_hz));
    auto next = Clock::now();
    while (!stop_) {
      if (client_) {
        try {
          cycle();
        } catch (const link::TransportError& e) {
          close_bus();
          {
            std::lock_guard lock(stats_mu_);
            stats_.connected = false;
          }
          error("bus leader on " + port_ + ": the bus went away (" + e.what() + "); reopening every " +
                std::to_string(kReopenEvery.count()) + " ms");
        }
      } else {
        // Lost: reopen and set every servo up again (a power-cycled servo wakes with torque off,
        // but one that was swapped may not).
        const std::string why = open_and_check(Clock::now());
        if (why.empty()) {
          std::lock_guard lock(stats_mu_);
          stats_.connected = true;
        } else {
          close_bus();
          std::lock_guard lock(stats_mu_);
          stats_.last_error = "bus leader on " + port_ + ": reopening: " + why;
        }
        if (!client_ && wait_until(Clock::now() + kReopenEvery)) return;
        next = Clock::now();
        continue;
      }
      next += period;
      const auto now = Clock::now();
      if (next < now - period) next = now;  // behind by more than a cycle: do not catch up in a burst
      if (wait_until(next)) return;
    }
  }

  link::TransportFactory open_;
  std::string port_;
  BusLeaderOptions o_;
  std::vector<Servo> servos_;
  std::unique_ptr<link::Transport> transport_;
  std::unique_ptr<bus::BusClient> client_;
  Sink* sink_ = nullptr;
  std::uint32_t seq_ = 0;
  std::thread thread_;
  std::mutex wake_mu_;
  std::condition_variable wake_;
  std::atomic<bool> stop_{false};  // set under wake_mu_, so a waiting thread cannot miss it
  mutable std::mutex stats_mu_;
  DeviceStats stats_;
  std::string model_name_;
};

BusLeader::BusLeader(link::TransportFactory open, std::string port, BusLeaderOptions options)
    : impl_(std::make_unique<Impl>(std::move(open), std::move(port), std::move(options))) {}
BusLeader::~BusLeader() { stop(); }
std::string BusLeader::describe() const { return impl_->describe(); }
void BusLeader::start(Sink& sink) { impl_->start(sink); }
void BusLeader::stop() noexcept { impl_->stop(); }
DeviceStats BusLeader::stats() const { return impl_->stats(); }

std::unique_ptr<InputDevice> make_bus_leader(const std::string& path, BusLeaderOptions options) {
  const unsigned baud = options.baud;
  return std::make_unique<BusLeader>(link::serial_factory(path, baud), path, std::move(options));
}

}  // namespace telearm::input
