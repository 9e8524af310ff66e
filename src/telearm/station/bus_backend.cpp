// bus_backend.cpp — the bus-servo backend and its bus thread; see bus_backend.hpp. The
// telearm-bussim child of `bussim` is a link::SimulatedArm, like avrsim's.
#include "telearm/station/bus_backend.hpp"
#include "telearm/station/stallable_transport.hpp"


#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <mutex>
#include <optional>
#include <thread>

#include "telearm/bus/bus_client.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/simulated_arm.hpp"

namespace telearm::station {

// ---- units ------------------------------------------------------------------------------------

double TickMap::servo_deg_from_us(double us) const noexcept {
  return (us - pulse_min_us) * 180.0 / (pulse_max_us - pulse_min_us);
}
double TickMap::us_from_servo_deg(double deg) const noexcept {
  return pulse_min_us + (pulse_max_us - pulse_min_us) * deg / 180.0;
}
double TickMap::ticks_from_us(double us) const noexcept {
  return center_tick + dir * (servo_deg_from_us(us) - 90.0) * ticks_per_turn / 360.0;
}
double TickMap::us_from_ticks(double ticks) const noexcept {
  return us_from_servo_deg(90.0 + (ticks - center_tick) / (dir * ticks_per_turn / 360.0));
}
bool TickMap::travel_crosses_seam() const noexcept {
  const double a = ticks_from_us(pulse_min_us), b = ticks_from_us(pulse_max_us);
  return std::floor(std::min(a, b) / ticks_per_turn) != std::floor(std::max(a, b) / ticks_per_turn);
}

double unwrap_ticks(double raw, double reference, double ticks_per_turn) noexcept {
  return raw + ticks_per_turn * std::round((reference - raw) / ticks_per_turn);
}

namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

const bus::ModelInfo& resolve_model(bus::Protocol protocol, const std::string& name) {
  std::string n = name;
  if (n.empty()) n = protocol == bus::Protocol::feetech ? "sts3215" : "xl430-w250";
  if (n == "xl330") n = "xl330-m288";
  if (n == "xl430") n = "xl430-w250";
  if (n == "xm430") n = "xm430-w350";
  const bus::ModelInfo& m = bus::require_model(n);
  if (m.protocol != protocol)
    throw BackendError("servo model " + std::string(m.name) + " speaks " + std::string(bus::protocol_name(m.protocol)) +
                       ", not " + std::string(bus::protocol_name(protocol)));
  return m;
}

std::string model_label(bus::Protocol protocol, std::uint16_t number) {
  const bus::ModelInfo* m = bus::find_model(protocol, number);
  return std::to_string(number) + " (" + (m ? std::string(m->name) : std::string("unknown")) + ")";
}

enum class Command { arm, disarm, estop, reset };

struct Request {
  Command command;
  bool done = false;
  BackendResult result;
};

constexpr auto kReconnectEvery = 200ms;
constexpr auto kCommandWait = 2000ms;

class BusBackend final : public RobotBackend, private BackendTestHooks {
 public:
  using Opener = std::function<BusPort(std::chrono::milliseconds)>;

  BusBackend(std::string description, Opener opener, BusBackendOptions o)
      : initial_description_(std::move(description)), opener_(std::move(opener)), o_(std::move(o)),
        model_(resolve_model(o_.protocol, o_.model)) {
    if (o_.ids.empty())
      for (int i = 1; i <= kBackendChannels; ++i) o_.ids.push_back(static_cast<std::uint8_t>(i));
    if (o_.ids.size() > static_cast<std::size_t>(kBackendChannels))
      throw BackendError("bus backend: " + std::to_string(o_.ids.size()) + " servo ids (expected at most " +
                         std::to_string(kBackendChannels) + ", one per channel)");
    const int max_id = o_.protocol == bus::Protocol::feetech ? 253 : 252;
    for (std::size_t i = 0; i < o_.ids.size(); ++i) {
      if (o_.ids[i] > max_id)
        throw BackendError("bus backend: servo id " + std::to_string(o_.ids[i]) + " (expected 0.." + std::to_string(max_id) + ")");
      for (std::size_t j = 0; j < i; ++j)
        if (o_.ids[i] == o_.ids[j]) throw BackendError("bus backend: servo id " + std::to_string(o_.ids[i]) + " given twice");
    }
    if (!(o_.pulse_min_us < o_.pulse_max_us))
      throw BackendError("bus backend: pulse range " + std::to_string(o_.pulse_min_us) + ".." + std::to_string(o_.pulse_max_us) +
                         " µs (expected increasing)");
    if (!(o_.cycle_hz >= 1 && o_.cycle_hz <= 1000))
      throw BackendError("bus backend: cycle rate " + std::to_string(o_.cycle_hz) + " Hz (expected 1..1000)");
    if (!(o_.max_speed_deg_per_s > 0)) throw BackendError("bus backend: max speed must be > 0 deg/s");
    for (int d : o_.dir)
      if (d != 1 && d != -1) throw BackendError("bus backend: dir " + std::to_string(d) + " (expected +1 or -1)");
    n_ = o_.ids.size();
    const double turn = model_.ticks_per_turn;
    for (std::size_t i = 0; i < kBackendChannels; ++i) {
      // Ticks given in the frame of a servo holding frame_homing_offset -> the raw frame
      // (Feetech: Present = Actual - Offset; Dynamixel: Present = Actual + Offset).
      const double h = o_.frame_homing_offset[i];
      if (!std::isfinite(h)) throw BackendError("bus backend: homing offset of channel " + std::to_string(i) + " is not finite");
      const double to_raw = o_.protocol == bus::Protocol::feetech ? h : -h;
      maps_[i] = TickMap{o_.center_tick[i] + to_raw, o_.dir[i], turn, o_.pulse_min_us, o_.pulse_max_us};
      lo_us_[i] = o_.pulse_min_us;
      hi_us_[i] = o_.pulse_max_us;
      if (std::isfinite(o_.min_tick[i]) || std::isfinite(o_.max_tick[i])) {
        if (!(std::isfinite(o_.min_tick[i]) && std::isfinite(o_.max_tick[i]) && o_.min_tick[i] < o_.max_tick[i]))
          throw BackendError("bus backend: tick range of channel " + std::to_string(i) + " (expected min < max, both given)");
        const double a = maps_[i].us_from_ticks(o_.min_tick[i] + to_raw), b = maps_[i].us_from_ticks(o_.max_tick[i] + to_raw);
        lo_us_[i] = std::min(a, b);
        hi_us_[i] = std::max(a, b);
      }
      goal_us_[i] = maps_[i].us_from_servo_deg(90);
      current_us_[i] = goal_us_[i];
    }
    for (std::size_t i = 0; i < n_; ++i) servos_[i].id = o_.ids[i];
  }

  ~BusBackend() override {
    {
      std::lock_guard lock(cmd_mu_);
      stop_ = true;
    }
    cmd_cv_.notify_all();
    if (thread_.joinable()) thread_.join();
    close_port();
    port_ = BusPort{};
  }

  [[nodiscard]] std::string describe() const override {
    std::lock_guard lock(status_mu_);
    return description_.empty() ? initial_description_ : description_;
  }
  [[nodiscard]] BackendCapabilities capabilities() const override { return {}; }

  void connect(std::chrono::milliseconds timeout) override {
    if (thread_.joinable()) throw BackendError(describe() + ": already connected");
    try {
      port_ = opener_(timeout);
    } catch (const std::exception& e) {
      fail_connect(initial_description_ + ": " + e.what());
    }
    {
      std::lock_guard lock(status_mu_);
      description_ = port_.description;
    }
    // Retried within the timeout: servos still powering up, or an emulator whose pty was not
    // yet open when the first PINGs went out, answer a moment later.
    const auto deadline = Clock::now() + timeout;
    std::string why = open_and_check();
    while (!why.empty() && Clock::now() + 100ms < deadline) {
      close_port();
      std::this_thread::sleep_for(100ms);
      why = open_and_check();
    }
    if (!why.empty()) {
      close_port();
      fail_connect(port_.description + ": " + why);
    }
    ++generation_;
    connected_ = true;
    publish(Clock::now());
    thread_ = std::thread([this] { bus_loop(); });
  }

  void send_pulses(std::span<const double, kBackendChannels> pulses_us) noexcept override {
    if (!armed_.load(std::memory_order_acquire)) {
      counters_.skipped.fetch_add(1, std::memory_order_relaxed);
      return;
    }
    std::array<double, kBackendChannels> us{};
    std::uint8_t mask = 0;
    for (std::size_t i = 0; i < us.size(); ++i) {
      const double v = pulses_us[i];
      if (!std::isfinite(v)) {  // never guess a position for NaN/inf: drop the whole target
        counters_.refused.fetch_add(1, std::memory_order_relaxed);
        return;
      }
      // The servo's usable range is the calibration's 0..180 deg (or its bus range in ticks):
      // outside it, clamped and reported.
      us[i] = std::clamp(v, lo_us_[i], hi_us_[i]);
      if (us[i] != v && i < n_) mask = static_cast<std::uint8_t>(mask | (1u << i));
    }
    {
      std::lock_guard lock(pending_mu_);
      if (has_pending_) counters_.skipped.fetch_add(1, std::memory_order_relaxed);  // overwritten before it went out
      pending_us_ = us;
      pending_mask_ = mask;
      has_pending_ = true;
    }
  }

  BackendResult arm() override {
    if (!connected_.load()) return {false, "arm: not connected (" + last_error() + ")"};
    if (estop_latched_.load()) return {false, "arm: e-stop is latched: reset first (reset never arms)"};
    if (link_lost_.load()) return {false, "arm: the bus lost a servo (link_lost): reset first, once every servo answers"};
    return run(Command::arm, "arm");
  }
  BackendResult disarm() override {
    armed_.store(false);
    drop_pending();
    return run(Command::disarm, "disarm");
  }
  BackendResult estop() override {
    // Latched here, before the bus thread hears of it: no goal goes out from now on.
    estop_latched_.store(true);
    armed_.store(false);
    drop_pending();
    if (!connected_.load()) return {true, {}};  // nothing to switch off; the latch stands for the reconnection
    return run(Command::estop, "estop");
  }
  BackendResult reset() override { return run(Command::reset, "reset"); }

  [[nodiscard]] BackendStatus status() const override {
    BackendStatus s;
    {
      std::lock_guard lock(status_mu_);
      s = snapshot_;
    }
    // Live: what the command threads changed since the bus thread's last publish.
    if (!connected_.load()) s.device = DeviceStatus::disconnected;
    else if (estop_latched_.load()) s.device = DeviceStatus::estop;
    else if (s.device == DeviceStatus::armed && !armed_.load()) s.device = DeviceStatus::disarmed;
    counters_.copy_to(s);
    s.last_clamp_mask = clamp_mask_.load();
    return s;
  }
  [[nodiscard]] std::string last_error() const override {
    std::lock_guard lock(status_mu_);
    return last_error_;
  }
  [[nodiscard]] std::string firmware() const override {
    std::lock_guard lock(status_mu_);
    return firmware_;
  }
  BackendTestHooks* test_hooks() noexcept override { return this; }

 private:
  struct Servo {
    std::uint8_t id = 0;
    double shift_ticks = 0;  // raw (Homing_Offset 0) ticks = register ticks + shift
    double ticks = 0;        // latest present position, raw frame, unwrapped
    bool seen = false;
    Clock::time_point last_ok{};
    std::uint8_t fault_bits = 0, hardware_bits = 0;
    std::uint64_t replies_ok = 0, missed = 0;
    double load_percent = 0, voltage_v = 0, temperature_c = 0;
  };

  void drop_link() override { drop_requested_.store(true); }
  void stall_link(bool stalled) override { stalled_->store(stalled); }

  [[noreturn]] void fail_connect(const std::string& why) {
    {
      std::lock_guard lock(status_mu_);
      last_error_ = why;
    }
    throw BackendError(why);
  }

  void set_error(const std::string& why) {
    std::lock_guard lock(status_mu_);
    last_error_ = why;
  }

  void drop_pending() {
    std::lock_guard lock(pending_mu_);
    if (has_pending_) counters_.skipped.fetch_add(1);  // a target stored before this command must not follow it
    has_pending_ = false;
  }

  BackendResult run(Command c, const char* what) {
    if (!thread_.joinable()) return {false, std::string(what) + ": not connected (call connect() first)"};
    auto r = std::make_shared<Request>();
    r->command = c;
    std::unique_lock lock(cmd_mu_);
    // An e-stop goes ahead of every command still waiting.
    if (c == Command::estop) requests_.push_front(r);
    else requests_.push_back(r);
    cmd_cv_.notify_all();
    if (!done_cv_.wait_for(lock, kCommandWait, [&] { return r->done; }))
      return {false, std::string(what) + ": the bus thread did not finish it within " + std::to_string(kCommandWait.count()) +
                         " ms" + (c == Command::estop ? " (the e-stop is latched here all the same)" : "")};
    return r->result;
  }

  bus::BusClientOptions client_options() const {
    bus::BusClientOptions co;
    co.protocol = o_.protocol;
    co.endian = model_.endian;
    co.reply_timeout = o_.reply_timeout;
    co.max_retries = o_.max_retries;
    return co;
  }

  const bus::Register& reg(std::string_view name) const { return model_.require(name); }

  void close_port() {
    client_.reset();
    if (transport_) {
      try {
        transport_->close();
      } catch (const std::exception&) {
      }
      transport_.reset();
    }
  }

  // A write that must be answered; "" or what went wrong, naming the servo.
  std::string write_checked(std::uint8_t id, std::string_view name, std::int64_t value) {
    const bus::Register& r = reg(name);
    const bus::ServoReply rep = client_->write(id, r.address, r.size, bus::encode_register(r, value));
    if (rep.ok()) return {};
    // Feetech: an error byte is a status flag (the write was applied); Dynamixel: an error number refuses it.
    if (rep.failure == bus::Failure::error_bits &&
        (o_.protocol == bus::Protocol::feetech || bus::dynamixel::error_number(rep.error) == bus::dynamixel::ErrorNumber::none))
      return {};
    return "servo id " + std::to_string(id) + ": writing " + std::string(name) + " = " + std::to_string(value) + " failed (" +
           rep.detail + ")";
  }

  std::optional<std::int64_t> read_reg(std::uint8_t id, std::string_view name, std::string& problem) {
    const bus::Register& r = reg(name);
    const bus::ServoReply rep = client_->read(id, r.address, r.size);
    if (rep.value) return bus::decode_register(r, *rep.value);
    problem = "servo id " + std::to_string(id) + ": reading " + std::string(name) + " failed (" + rep.detail + ")";
    return std::nullopt;
  }

  void broadcast_torque(bool on) {
    const bus::Register& r = reg("Torque_Enable");
    client_->write(bus::feetech::kBroadcastId, r.address, r.size, on ? 1u : 0u);
  }

  // Opens the port and checks and sets up every servo: "" when all is well, else every problem.
  // Leaves the servos with torque off and the goals at their present positions.
  std::string open_and_check() {
    close_port();
    try {
      transport_ = std::make_unique<StallableTransport>(port_.open(), stalled_);
    } catch (const std::exception& e) {
      return e.what();
    }
    client_ = std::make_unique<bus::BusClient>(*transport_, client_options());
    try {
      return check_servos();
    } catch (const link::TransportError& e) {
      return e.what();
    }
  }

  std::string check_servos() {
    // 1. Every configured id answers, with the configured model.
    std::vector<std::string> problems;
    for (std::size_t i = 0; i < n_; ++i) {
      const std::uint8_t id = servos_[i].id;
      const bus::ServoReply r = client_->ping(id);
      if (!r.value) {
        problems.push_back("servo id " + std::to_string(id) + " (channel " + std::to_string(i) + ") did not answer: " + r.detail);
      } else if (*r.value != model_.model_number) {
        problems.push_back("servo id " + std::to_string(id) + " (channel " + std::to_string(i) + ") is model " +
                           model_label(o_.protocol, static_cast<std::uint16_t>(*r.value)) + ", expected " +
                           model_label(o_.protocol, model_.model_number));
      }
    }
    const auto joined = [&] {
      std::string out;
      for (const auto& p : problems) {
        if (!out.empty()) out += "; ";
        out += p;
      }
      return out;
    };
    if (!problems.empty()) return joined();

    std::string problem;
    for (std::size_t i = 0; i < n_ && problem.empty(); ++i) {
      Servo& s = servos_[i];
      // 2. Torque off: nothing moves until arm().
      problem = write_checked(s.id, "Torque_Enable", 0);
      if (!problem.empty()) break;
      // 3. EEPROM, only what differs: no return delay (LeRobot does the same), position control
      // (Dynamixel), and a Homing_Offset that keeps the joint's travel off the seam.
      const bool feetech = o_.protocol == bus::Protocol::feetech;
      const auto delay = read_reg(s.id, "Return_Delay_Time", problem);
      const auto offset = read_reg(s.id, "Homing_Offset", problem);
      std::optional<std::int64_t> mode;
      if (!feetech) mode = read_reg(s.id, "Operating_Mode", problem);
      if (!problem.empty()) break;
      const double turn = model_.ticks_per_turn;
      const TickMap& m = maps_[i];
      // Feetech: Present = Actual - Offset; Dynamixel: Present = Actual + Offset.
      const auto shift_of = [&](std::int64_t off) { return feetech ? static_cast<double>(off) : -static_cast<double>(off); };
      std::int64_t want_offset = *offset;
      const double lo = std::min(m.ticks_from_us(lo_us_[i]), m.ticks_from_us(hi_us_[i])) - shift_of(*offset);
      const double hi = std::max(m.ticks_from_us(lo_us_[i]), m.ticks_from_us(hi_us_[i])) - shift_of(*offset);
      if (lo < 0 || hi > turn - 1) {
        // Centre the travel in the register frame: register = raw - shift = turn / 2 at center_tick.
        double shift = std::round(m.center_tick - turn / 2);
        if (feetech) {
          const auto half = static_cast<double>(reg("Homing_Offset").max);
          while (shift > half) shift -= turn;  // Feetech readings wrap: a whole turn is the same frame
          while (shift < -half) shift += turn;
        }
        want_offset = feetech ? static_cast<std::int64_t>(shift) : -static_cast<std::int64_t>(shift);
      }
      const bool eeprom = *delay != 0 || want_offset != *offset || (mode && *mode != 3);
      if (eeprom) {
        // Feetech: Lock 0 so the EEPROM writes are kept, Lock 1 after (as LeRobot). Dynamixel
        // takes EEPROM writes only with torque off, which it is by now.
        if (feetech) problem = write_checked(s.id, "Lock", 0);
        if (problem.empty() && *delay != 0) problem = write_checked(s.id, "Return_Delay_Time", 0);
        if (problem.empty() && want_offset != *offset) problem = write_checked(s.id, "Homing_Offset", want_offset);
        if (problem.empty() && mode && *mode != 3) problem = write_checked(s.id, "Operating_Mode", 3);
        if (feetech) {
          const std::string relock = write_checked(s.id, "Lock", 1);
          if (problem.empty()) problem = relock;
        }
        if (!problem.empty()) break;
      }
      s.shift_ticks = shift_of(want_offset);
      // 4. Speed and acceleration limits (RAM).
      const double ticks_per_s = o_.max_speed_deg_per_s * turn / 360.0;
      if (feetech) {
        problem = write_checked(s.id, "Goal_Velocity", std::clamp<std::int64_t>(std::llround(ticks_per_s), 1, 32767));
        if (problem.empty()) problem = write_checked(s.id, "Acceleration", std::clamp(o_.feetech_acceleration, 0, 254));
      } else {
        // Profile_Velocity unit: 0.229 rev/min.
        const double units = ticks_per_s / turn * 60.0 / 0.229;
        problem = write_checked(s.id, "Profile_Velocity", std::clamp<std::int64_t>(std::llround(units), 1, 32767));
        if (problem.empty())
          problem = write_checked(s.id, "Profile_Acceleration", std::clamp(o_.dynamixel_profile_acceleration, 0, 32767));
      }
    }
    if (!problem.empty()) return problem;

    // 5. Firmware, for firmware().
    std::string fw = std::string(model_.name) + " x" + std::to_string(n_) + " (" + std::string(bus::protocol_name(o_.protocol));
    if (o_.protocol == bus::Protocol::feetech) {
      const auto major = read_reg(servos_[0].id, "Firmware_Major_Version", problem);
      const auto minor = read_reg(servos_[0].id, "Firmware_Minor_Version", problem);
      if (major && minor) fw += ", firmware " + std::to_string(*major) + "." + std::to_string(*minor);
    } else if (const auto v = read_reg(servos_[0].id, "Firmware_Version", problem)) {
      fw += ", firmware " + std::to_string(*v);
    }
    fw += ")";
    problem.clear();

    // 6. Where they are: the goals start there.
    const auto now = Clock::now();
    for (auto& s : servos_) s.seen = false;
    read_positions(now);
    for (std::size_t i = 0; i < n_; ++i)
      if (!servos_[i].seen) problems.push_back("servo id " + std::to_string(servos_[i].id) + " did not report its position");
    if (!problems.empty()) return joined();
    for (std::size_t i = 0; i < n_; ++i) goal_us_[i] = current_us_[i];
    torque_on_ = false;
    {
      std::lock_guard lock(status_mu_);
      firmware_ = fw;
      last_error_.clear();
    }
    return {};
  }

  // One SYNC_READ of Present_Position; updates the servos that answered.
  void read_positions(Clock::time_point now) {
    const bus::Register& r = reg("Present_Position");
    std::array<std::uint8_t, kBackendChannels> ids{};
    for (std::size_t i = 0; i < n_; ++i) ids[i] = servos_[i].id;
    const auto replies = client_->sync_read(r.address, r.size, std::span<const std::uint8_t>(ids.data(), n_));
    const double turn = model_.ticks_per_turn;
    for (std::size_t i = 0; i < n_; ++i) {
      Servo& s = servos_[i];
      const bus::ServoReply& rep = replies[i];
      note_error(s, rep.error);
      if (!rep.value) {
        ++s.missed;
        continue;
      }
      const double reg_ticks = static_cast<double>(bus::decode_register(r, *rep.value));
      double raw = reg_ticks + s.shift_ticks;
      // Feetech reads single-turn (0..4095): continue from the last reading (or from the centre
      // at the first), so a joint that passes the seam reads on continuously.
      if (o_.protocol == bus::Protocol::feetech) raw = unwrap_ticks(raw, s.seen ? s.ticks : maps_[i].center_tick, turn);
      s.ticks = raw;
      s.seen = true;
      s.last_ok = now;
      ++s.replies_ok;
      current_us_[i] = maps_[i].us_from_ticks(raw);
    }
  }

  void note_error(Servo& s, std::uint8_t error) {
    if (o_.protocol == bus::Protocol::feetech) {
      s.fault_bits = error;  // the error byte is in servo_fault's layout
      return;
    }
    // Dynamixel: the alert bit says "read Hardware_Error_Status" (the lower-rate reads do);
    // the low bits are this instruction's error number, not a servo fault.
    if (!bus::dynamixel::alert(error)) {
      s.fault_bits = 0;
      s.hardware_bits = 0;
    } else {
      s.fault_bits = s.hardware_bits != 0 ? s.hardware_bits : servo_fault::alert;
    }
  }

  static std::uint8_t map_hardware_error(std::int64_t hes) {
    std::uint8_t out = 0;
    if (hes & 0x01) out |= servo_fault::voltage;
    if (hes & 0x04) out |= servo_fault::overheat;
    if (hes & 0x08) out |= servo_fault::angle;
    if (hes & 0x10) out |= servo_fault::overcurrent;
    if (hes & 0x20) out |= servo_fault::overload;
    return out;
  }

  // The lower-rate reads, one group per call: load, voltage, temperature and (Dynamixel)
  // Hardware_Error_Status. Packed reads where the registers are adjacent.
  void slow_read(int group) {
    std::array<std::uint8_t, kBackendChannels> ids{};
    for (std::size_t i = 0; i < n_; ++i) ids[i] = servos_[i].id;
    const std::span<const std::uint8_t> id_span(ids.data(), n_);
    const bool feetech = o_.protocol == bus::Protocol::feetech;
    const int groups = feetech ? 1 : 3;
    group %= groups;
    if (feetech || group == 0) {
      // Feetech: Present_Load (2) Present_Voltage (1) Present_Temperature (1) from 60; Dynamixel:
      // Present_Input_Voltage (2) Present_Temperature (1) from 144.
      const std::uint16_t at = reg(feetech ? "Present_Load" : "Present_Input_Voltage").address;
      const auto replies = client_->sync_read(at, 4, id_span);
      for (std::size_t i = 0; i < n_; ++i) {
        if (!replies[i].value) continue;
        const std::uint32_t v = *replies[i].value;
        if (feetech) {
          servos_[i].load_percent = static_cast<double>(bus::decode_register(reg("Present_Load"), v & 0xFFFFu)) / 10.0;
          servos_[i].voltage_v = static_cast<double>((v >> 16) & 0xFFu) / 10.0;
          servos_[i].temperature_c = static_cast<double>((v >> 24) & 0xFFu);
        } else {
          servos_[i].voltage_v = static_cast<double>(v & 0xFFFFu) / 10.0;
          servos_[i].temperature_c = static_cast<double>((v >> 16) & 0xFFu);
        }
      }
      return;
    }
    if (group == 1) {
      const bus::Register* load = model_.find("Present_Load");
      const bus::Register& r = load ? *load : reg("Present_Current");
      const auto replies = client_->sync_read(r.address, r.size, id_span);
      for (std::size_t i = 0; i < n_; ++i)
        if (replies[i].value) {
          const double v = static_cast<double>(bus::decode_register(r, *replies[i].value));
          servos_[i].load_percent = load ? v / 10.0 : 100.0 * v / static_cast<double>(r.max);  // 0.1 %, or of the current limit
        }
      return;
    }
    const bus::Register& r = reg("Hardware_Error_Status");
    const auto replies = client_->sync_read(r.address, r.size, id_span);
    for (std::size_t i = 0; i < n_; ++i)
      if (replies[i].value) {
        servos_[i].hardware_bits = map_hardware_error(bus::decode_register(r, *replies[i].value));
        note_error(servos_[i], replies[i].error);
      }
  }

  void write_goals() {
    const bus::Register& r = reg("Goal_Position");
    const double turn = model_.ticks_per_turn;
    std::array<bus::IdValue, kBackendChannels> values{};
    for (std::size_t i = 0; i < n_; ++i) {
      const double reg_ticks = std::clamp(std::round(maps_[i].ticks_from_us(goal_us_[i]) - servos_[i].shift_ticks), 0.0, turn - 1);
      values[i] = {servos_[i].id, bus::encode_register(r, static_cast<std::int64_t>(reg_ticks))};
    }
    client_->sync_write(r.address, r.size, std::span<const bus::IdValue>(values.data(), n_));
  }

  // Runs on the bus thread.
  BackendResult execute(Command c) {
    const char* what = c == Command::arm ? "arm" : c == Command::disarm ? "disarm" : c == Command::estop ? "estop" : "reset";
    if (!client_) {
      if (c == Command::estop) return {true, {}};  // latched host side; the reconnection leaves torque off
      return {false, std::string(what) + ": the bus is not connected (" + last_error() + ")"};
    }
    switch (c) {
      case Command::estop:
      case Command::disarm:
        armed_.store(false);
        // Broadcast, twice: no reply to wait for, and one lost packet does not leave a servo on.
        broadcast_torque(false);
        broadcast_torque(false);
        torque_on_ = false;
        return {true, {}};
      case Command::reset: {
        const auto now = Clock::now();
        read_positions(now);
        std::string silent;
        for (std::size_t i = 0; i < n_; ++i)
          if (now - servos_[i].last_ok > o_.stale_after) {
            if (!silent.empty()) silent += ", ";
            silent += std::to_string(servos_[i].id);
          }
        if (!silent.empty()) return {false, "reset: servo id " + silent + " still not answering"};
        broadcast_torque(false);
        torque_on_ = false;
        armed_.store(false);
        link_lost_.store(false);
        estop_latched_.store(false);
        return {true, {}};
      }
      case Command::arm: {
        if (estop_latched_.load()) return {false, "arm: e-stop is latched: reset first (reset never arms)"};
        if (link_lost_.load()) return {false, "arm: the bus lost a servo (link_lost): reset first"};
        // Goal := present first, so nothing jumps when the torque comes on.
        const auto now = Clock::now();
        std::array<std::uint64_t, kBackendChannels> before{};
        for (std::size_t i = 0; i < n_; ++i) before[i] = servos_[i].replies_ok;
        read_positions(now);
        for (std::size_t i = 0; i < n_; ++i)
          if (servos_[i].replies_ok == before[i])
            return {false, "arm: servo id " + std::to_string(servos_[i].id) + " did not report its position"};
        for (std::size_t i = 0; i < n_; ++i) goal_us_[i] = current_us_[i];
        write_goals();
        for (std::size_t i = 0; i < n_; ++i) {
          // An e-stop pressed meanwhile (its request waits behind this one) stops the arming at
          // the next servo, not after the last: on a slow bus each write can take its retries.
          if (estop_latched_.load()) {
            broadcast_torque(false);
            torque_on_ = false;
            return {false, "arm: e-stopped while arming"};
          }
          const std::string problem = write_checked(servos_[i].id, "Torque_Enable", 1);
          if (!problem.empty()) {
            broadcast_torque(false);
            return {false, "arm: " + problem};
          }
        }
        torque_on_ = true;
        if (estop_latched_.load()) {  // an e-stop came meanwhile: it stands
          broadcast_torque(false);
          torque_on_ = false;
          return {false, "arm: e-stopped while arming"};
        }
        drop_pending();
        armed_.store(true, std::memory_order_release);
        return {true, {}};
      }
    }
    return {false, "unknown command"};
  }

  void lose_port(const std::string& why) {
    armed_.store(false);
    connected_.store(false);
    torque_on_ = false;
    close_port();
    ++link_losses_;
    set_error(why);
  }

  void bus_loop() {
    const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / o_.cycle_hz));
    auto next = Clock::now();
    auto next_reconnect = Clock::now();
    std::uint64_t cycle = 0;
    int slow_group = 0;
    for (;;) {
      std::shared_ptr<Request> req;
      {
        std::unique_lock lock(cmd_mu_);
        cmd_cv_.wait_until(lock, next, [&] { return stop_ || !requests_.empty(); });
        if (stop_) break;
        if (!requests_.empty()) {
          req = requests_.front();
          requests_.pop_front();
        }
      }
      if (req) {
        BackendResult r;
        try {
          r = execute(req->command);
        } catch (const link::TransportError& e) {
          lose_port(port_.description + ": " + e.what());
          // An e-stop stays latched here; the reconnection checks the servos with torque off.
          r = req->command == Command::estop ? BackendResult{true, {}} : BackendResult{false, e.what()};
        } catch (const std::exception& e) {
          r = {false, e.what()};
        }
        publish(Clock::now());  // before the caller hears the outcome: status() already shows it
        {
          std::lock_guard lock(cmd_mu_);
          req->result = std::move(r);
          req->done = true;
        }
        done_cv_.notify_all();
        continue;  // the next command, or the cycle, right after
      }
      try {
        if (drop_requested_.exchange(false) && client_) lose_port("test hook: link dropped");
        const auto now = Clock::now();
        next += period;
        if (next < now) next = now;  // a late cycle is not made up for
        if (!client_) {
          if (now >= next_reconnect) {
            next_reconnect = now + kReconnectEvery;
            const std::string why = open_and_check();
            if (why.empty()) {
              ++generation_;
              link_lost_.store(false);
              for (auto& s : servos_) s.fault_bits = 0;
              connected_.store(true);
            } else {
              close_port();
              set_error(port_.description + ": " + why);
            }
          }
          publish(now);
          continue;
        }
        control_cycle(now, cycle++, slow_group);
        publish(Clock::now());
      } catch (const link::TransportError& e) {
        lose_port(port_.description + ": " + e.what());
        publish(Clock::now());
      } catch (const std::exception& e) {
        // A bug or a value that does not fit: say so, keep the loop (nothing is armed after it).
        armed_.store(false);
        set_error(std::string("bus cycle: ") + e.what());
      }
    }
  }

  void control_cycle(Clock::time_point now, std::uint64_t cycle, int& slow_group) {
    const auto t0 = Clock::now();
    // 1. Goals: the latest target while armed (latest-value), re-sent every cycle (a SYNC_WRITE
    // has no reply: a servo that missed one gets the next).
    std::array<double, kBackendChannels> target{};
    std::uint8_t mask = 0;
    bool have = false;
    {
      std::lock_guard lock(pending_mu_);
      if (has_pending_) {
        target = pending_us_;
        mask = pending_mask_;
        has_pending_ = false;
        have = true;
      }
    }
    if (armed_.load()) {
      if (have) {
        for (std::size_t i = 0; i < kBackendChannels; ++i) goal_us_[i] = target[i];
        clamp_mask_.store(mask);
        counters_.sent.fetch_add(1);
      }
      write_goals();
    } else if (have) {
      counters_.skipped.fetch_add(1);  // disarmed (estop, link_lost, a lost port) after it was stored
    }
    // 2. Where they are.
    read_positions(now);
    if (o_.slow_read_every > 0 && cycle % static_cast<std::uint64_t>(o_.slow_read_every) == 0) slow_read(slow_group++);
    // 3. A servo silent too long: hold. No new goal goes out (the servos keep the last one);
    // only reset() leaves it.
    for (std::size_t i = 0; i < n_; ++i)
      if (Clock::now() - servos_[i].last_ok > o_.stale_after && !link_lost_.load()) {
        link_lost_.store(true);
        armed_.store(false);
        set_error("servo id " + std::to_string(servos_[i].id) + " (channel " + std::to_string(i) + ") silent for more than " +
                  std::to_string(o_.stale_after.count()) + " ms: holding (reset once it answers again)");
      }
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    cycle_ms_[cycle_count_ % cycle_ms_.size()] = ms;
    ++cycle_count_;
  }

  // Rebuilds the snapshot (bus thread, or connect() before it starts).
  void publish(Clock::time_point now) {
    BackendStatus s;
    s.generation = generation_;
    const bool connected = connected_.load();
    if (!connected) s.device = DeviceStatus::disconnected;
    else if (estop_latched_.load()) s.device = DeviceStatus::estop;
    else if (link_lost_.load()) s.device = DeviceStatus::link_lost;
    else s.device = armed_.load() ? DeviceStatus::armed : DeviceStatus::disarmed;
    s.outputs_on = connected && torque_on_;
    double oldest = 0;
    for (std::size_t c = 0; c < kBackendChannels; ++c) {
      s.commanded_us[c] = goal_us_[c];
      s.current_us[c] = current_us_[c];
    }
    // Disarmed, the goals follow the arm (a servo with torque off can be moved by hand).
    if (!torque_on_)
      for (std::size_t i = 0; i < n_; ++i) s.commanded_us[i] = goal_us_[i] = current_us_[i];
    bool all_seen = true;
    for (std::size_t i = 0; i < n_; ++i) {
      const Servo& v = servos_[i];
      ServoHealth& h = s.servos[i];
      h.id = v.id;
      h.fault_bits = v.fault_bits;
      h.silent_s = v.seen ? std::chrono::duration<double>(now - v.last_ok).count() : std::numeric_limits<double>::infinity();
      h.stale = !v.seen || now - v.last_ok > o_.stale_after;
      h.replies_ok = v.replies_ok;
      h.missed = v.missed;
      h.load_percent = v.load_percent;
      h.voltage_v = v.voltage_v;
      h.temperature_c = v.temperature_c;
      if (h.fault_bits) s.servo_fault_mask = static_cast<std::uint8_t>(s.servo_fault_mask | (1u << i));
      if (h.stale) s.servo_stale_mask = static_cast<std::uint8_t>(s.servo_stale_mask | (1u << i));
      all_seen = all_seen && v.seen;
      oldest = std::max(oldest, h.silent_s);
    }
    s.telemetry_age_s = connected && all_seen ? oldest : std::numeric_limits<double>::infinity();
    if (client_) {
      const bus::BusStats& b = client_->stats();
      bus_base_ = b;
    }
    const bus::BusStats& b = bus_base_;
    s.link.frames_sent = b.instructions_sent;
    s.link.frames_received = b.replies_ok;
    s.link.retransmits = b.retries;
    s.link.timeouts = b.timeouts;
    s.link.host_crc_errors = b.checksum_errors;
    s.link.host_framing_errors = b.wrong_id + b.bad_length;
    s.link.nacks = b.error_replies;
    s.link.connects = generation_;
    s.link.link_losses = link_losses_;
    // The bus round trip of a control cycle (goals out, positions back) stands in for the RTT.
    const std::size_t k = std::min<std::size_t>(cycle_count_, cycle_ms_.size());
    if (k > 0) {
      std::array<double, 256> v{};
      std::copy_n(cycle_ms_.begin(), k, v.begin());
      std::sort(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k));
      s.link.rtt.samples = cycle_count_;
      s.link.rtt.min_ms = v[0];
      s.link.rtt.max_ms = v[k - 1];
      s.link.rtt.p50_ms = v[k / 2];
      s.link.rtt.p99_ms = v[std::min(k - 1, k * 99 / 100)];
    }
    std::lock_guard lock(status_mu_);
    snapshot_ = s;
  }

  const std::string initial_description_;
  const Opener opener_;
  BusBackendOptions o_;
  const bus::ModelInfo& model_;
  std::size_t n_ = 0;
  std::array<TickMap, kBackendChannels> maps_{};
  std::array<double, kBackendChannels> lo_us_{}, hi_us_{};  // per channel: the goals' clamp (servo 0..180 deg or the bus range)

  // Bus thread only (and connect() before the thread starts).
  BusPort port_;
  std::unique_ptr<link::Transport> transport_;
  std::unique_ptr<bus::BusClient> client_;
  std::array<Servo, kBackendChannels> servos_{};
  std::array<double, kBackendChannels> goal_us_{}, current_us_{};
  bool torque_on_ = false;
  bus::BusStats bus_base_{};  // the last client's counters (kept while the port is down)
  std::uint64_t generation_ = 0, link_losses_ = 0;
  std::array<double, 256> cycle_ms_{};
  std::uint64_t cycle_count_ = 0;

  std::shared_ptr<std::atomic<bool>> stalled_ = std::make_shared<std::atomic<bool>>(false);
  std::atomic<bool> drop_requested_{false};
  std::atomic<bool> connected_{false}, armed_{false}, estop_latched_{false}, link_lost_{false};

  std::mutex pending_mu_;
  std::array<double, kBackendChannels> pending_us_{};
  std::uint8_t pending_mask_ = 0;
  bool has_pending_ = false;
  TargetCounters counters_;
  std::atomic<std::uint8_t> clamp_mask_{0};

  std::mutex cmd_mu_;
  std::condition_variable cmd_cv_, done_cv_;
  std::deque<std::shared_ptr<Request>> requests_;
  bool stop_ = false;

  mutable std::mutex status_mu_;
  BackendStatus snapshot_;
  std::string description_, last_error_, firmware_;

  std::thread thread_;
};

std::string join_ids(const std::vector<std::uint8_t>& ids) {
  std::string out;
  for (auto id : ids) {
    if (!out.empty()) out += ',';
    out += std::to_string(id);
  }
  return out;
}

}  // namespace

std::unique_ptr<RobotBackend> make_bus_backend(BusPort port, BusBackendOptions options) {
  const std::string description = port.description;
  return std::make_unique<BusBackend>(description, [port](std::chrono::milliseconds) { return port; }, std::move(options));
}

std::unique_ptr<RobotBackend> make_bus_serial_backend(const std::string& device, unsigned baud, BusBackendOptions options) {
  BusPort port;
  port.description = std::string(bus::protocol_name(options.protocol)) + " " + device + " @" + std::to_string(baud);
  port.open = link::serial_factory(device, baud);
  return make_bus_backend(std::move(port), std::move(options));
}

std::unique_ptr<RobotBackend> make_bussim_backend(const std::string& self_exe, std::vector<std::string> extra_args,
                                                  BusBackendOptions options) {
  const bus::ModelInfo& model = resolve_model(options.protocol, options.model);
  std::vector<std::uint8_t> ids = options.ids;
  if (ids.empty())
    for (int i = 1; i <= kBackendChannels; ++i) ids.push_back(static_cast<std::uint8_t>(i));
  std::vector<std::string> args{"--protocol", std::string(bus::protocol_name(options.protocol)), "--model", std::string(model.name),
                                "--ids",      join_ids(ids), "--exit-on-stdin-eof"};
  args.insert(args.end(), extra_args.begin(), extra_args.end());
  const std::string what = "bussim (" + std::string(model.name) + " x" + std::to_string(ids.size()) + " in telearm-bussim)";
  auto opener = [self_exe, args, what, model_name = std::string(model.name), n = ids.size(),
                 protocol = options.protocol](std::chrono::milliseconds timeout) {
    link::SimulatorProcessOptions so;
    so.exe = link::find_bussim_exe(self_exe);
    if (so.exe.empty()) throw BackendError("telearm-bussim not found (build it, or set TELEARM_BUSSIM)");
    so.args = args;
    so.ready_timeout = std::max(timeout, std::chrono::milliseconds(2000));
    auto sim = std::make_shared<link::SimulatedArm>(so);
    BusPort port;
    port.open = link::simulated_arm_factory(sim, 1'000'000);
    port.description = "bussim " + sim->pty() + " (" + std::string(bus::protocol_name(protocol)) + " " + model_name + " x" +
                       std::to_string(n) + ")";
    port.keep_alive = sim;
    return port;
  };
  return std::make_unique<BusBackend>(what, opener, std::move(options));
}

}  // namespace telearm::station
