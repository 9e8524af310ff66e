// legacy_backend.cpp — RobotBackend over link::LegacyThesisLink; see legacy_backend.hpp.
#include "telearm/station/legacy_backend.hpp"

#include <algorithm>
#include <cmath>

#include "telearm/link/serial_transport.hpp"

namespace telearm::station {
namespace {

using namespace std::chrono_literals;
constexpr double kServoMinUs = 544.0, kServoMaxUs = 2400.0;  // Arduino Servo library defaults

}  // namespace

int LegacyBackend::degrees_for_pulse(double pulse_us) noexcept {
  return static_cast<int>(std::lround((pulse_us - kServoMinUs) * 180.0 / (kServoMaxUs - kServoMinUs)));
}

double LegacyBackend::pulse_for_degrees(int degrees) noexcept {
  return kServoMinUs + degrees * (kServoMaxUs - kServoMinUs) / 180.0;
}

LegacyBackend::LegacyBackend(std::string device, link::LegacyOptions options)
    : device_(std::move(device)), options_(options) {
  // Before any packet the controller's boot sweep leaves every servo at 0°.
  from_us_.fill(pulse_for_degrees(0));
  to_us_ = from_us_;
}

LegacyBackend::~LegacyBackend() {
  {
    std::lock_guard lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (sender_.joinable()) sender_.join();
}

std::string LegacyBackend::describe() const { return "legacy " + device_ + " (thesis protocol, 9600 baud)"; }

void LegacyBackend::connect(std::chrono::milliseconds timeout) {
  if (link_) throw BackendError(describe() + ": already connected");
  std::unique_ptr<link::Transport> transport;
  try {
    transport = std::make_unique<link::SerialTransport>(device_, link::kLegacyBaud);
  } catch (const std::exception& e) {
    std::lock_guard lock(mu_);
    last_error_ = describe() + ": " + e.what();
    throw BackendError(last_error_);
  }
  const auto opened = Clock::now();
  link_ = std::make_unique<link::LegacyThesisLink>(std::move(transport), options_);
  {
    std::lock_guard lock(mu_);
    busy_until_ = opened + options_.boot_allowance;
    last_error_.clear();
    stats_.connects = 1;
  }
  // Nothing can be confirmed while the controller boots; report "connected" once it listens.
  std::this_thread::sleep_until(std::min(opened + options_.boot_allowance, opened + timeout));
  state_.store(DeviceStatus::disarmed);
  sender_ = std::thread([this] { sender_loop(); });
}

void LegacyBackend::send_pulses(std::span<const double, kBackendChannels> pulses_us) noexcept {
  if (state_.load(std::memory_order_acquire) != DeviceStatus::armed) {
    counters_.skipped.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  for (double v : pulses_us) {
    if (!std::isfinite(v)) {
      counters_.refused.fetch_add(1, std::memory_order_relaxed);
      return;
    }
  }
  {
    std::lock_guard lock(mu_);
    if (has_pending_) counters_.skipped.fetch_add(1, std::memory_order_relaxed);
    std::copy(pulses_us.begin(), pulses_us.end(), pending_us_.begin());
    has_pending_ = true;
  }
  cv_.notify_one();
}

void LegacyBackend::sender_loop() {
  std::unique_lock lock(mu_);
  for (;;) {
    // Pacing: not while the device sweeps (or boots), then only with something to send.
    cv_.wait_until(lock, busy_until_, [this] { return stop_; });
    if (stop_) return;
    if (Clock::now() < busy_until_) continue;
    cv_.wait(lock, [this] { return stop_ || has_pending_; });
    if (stop_) return;
    const auto pulses = pending_us_;
    has_pending_ = false;
    if (state_.load() != DeviceStatus::armed) {
      counters_.skipped.fetch_add(1);
      continue;
    }
    link::ServoDegrees deg{};
    for (std::size_t i = 0; i < deg.size(); ++i) deg[i] = degrees_for_pulse(pulses[i]);
    lock.unlock();
    link::LegacyResult r;
    std::string error;
    try {
      r = link_->send_target(deg);  // bounded: confirm_margin x max_tries
    } catch (const std::exception& e) {
      error = e.what();
    }
    lock.lock();
    counters_.sent.fetch_add(1);
    stats_.frames_sent += static_cast<std::uint64_t>(std::max(r.tries, 1));
    stats_.retransmits += static_cast<std::uint64_t>(std::max(r.tries - 1, 0));
    if (!error.empty()) {
      // The port went away (unplugged, simulator gone): no reconnection for this protocol.
      last_error_ = describe() + ": " + error;
      state_.store(DeviceStatus::disconnected);
      ++stats_.link_losses;
      counters_.refused.fetch_add(1);
      continue;
    }
    if (!r.confirmed) {
      last_error_ = r.message;
      ++stats_.timeouts;
      counters_.refused.fetch_add(1);
      // Latest value: unless a newer target arrived, this one is still wanted; try it again
      // shortly (a repeated target is idempotent). Typical cause: the controller was still
      // booting (its blink code and sweep to 0° take longer when it runs slow, e.g. in simavr).
      if (!has_pending_) {
        pending_us_ = pulses;
        has_pending_ = true;
      }
      busy_until_ = Clock::now() + 200ms;
      continue;
    }
    ++stats_.acks;
    last_error_.clear();
    clamp_mask_ = r.clamped_mask;
    const auto now = Clock::now();
    // Where the arm is now (mid-sweep or not) is where the new sweep starts.
    const double f = sweep_end_ > sweep_start_
                         ? std::clamp(std::chrono::duration<double>(now - sweep_start_) /
                                          std::chrono::duration<double>(sweep_end_ - sweep_start_), 0.0, 1.0)
                         : 1.0;
    for (std::size_t i = 0; i < from_us_.size(); ++i) {
      from_us_[i] = from_us_[i] + f * (to_us_[i] - from_us_[i]);
      to_us_[i] = pulse_for_degrees(r.sent[i]);
    }
    sweep_start_ = now;
    sweep_end_ = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(r.sweep_s));
    busy_until_ = sweep_end_;
  }
}

BackendStatus LegacyBackend::status() const {
  BackendStatus s;
  std::lock_guard lock(mu_);
  s.device = state_.load();
  const bool connected = s.device != DeviceStatus::disconnected;
  s.outputs_on = connected;  // the thesis controller drives its servos whenever it is powered
  const auto now = Clock::now();
  const double f = now >= sweep_end_ || sweep_end_ <= sweep_start_
                       ? 1.0
                       : std::chrono::duration<double>(now - sweep_start_) /
                             std::chrono::duration<double>(sweep_end_ - sweep_start_);
  for (std::size_t i = 0; i < s.current_us.size(); ++i) {
    s.commanded_us[i] = to_us_[i];
    // Whole degrees, as the device can only be at whole degrees.
    const double us = from_us_[i] + f * (to_us_[i] - from_us_[i]);
    s.current_us[i] = f >= 1.0 ? to_us_[i] : pulse_for_degrees(degrees_for_pulse(us));
  }
  s.generation = stats_.connects;
  counters_.copy_to(s);
  s.last_clamp_mask = clamp_mask_;
  s.link = stats_;
  return s;
}

BackendResult LegacyBackend::set_state(DeviceStatus to, const char* what) {
  std::lock_guard lock(mu_);
  const DeviceStatus from = state_.load();
  auto refuse = [&](const char* why) {
    std::string m = what;
    m += ": ";
    m += why;
    return BackendResult{false, m};
  };
  if (from == DeviceStatus::disconnected) return refuse("not connected");
  if (to == DeviceStatus::armed && from == DeviceStatus::estop) return refuse("e-stop latched (host side); reset() first");
  if (to == DeviceStatus::disarmed && from == DeviceStatus::estop && std::string(what) == "disarm")
    return refuse("e-stop latched (host side); reset() first");
  if (to != DeviceStatus::armed) {
    if (has_pending_) counters_.skipped.fetch_add(1);  // a target stored before this must not follow it
    has_pending_ = false;
  }
  state_.store(to);
  return {true, {}};
}

BackendResult LegacyBackend::arm() { return set_state(DeviceStatus::armed, "arm"); }
BackendResult LegacyBackend::disarm() { return set_state(DeviceStatus::disarmed, "disarm"); }
BackendResult LegacyBackend::estop() {
  BackendResult r = set_state(DeviceStatus::estop, "estop");
  // The thesis controller has no e-stop: we stop sending; a sweep in progress runs to its end.
  if (r.ok) r.message = "host-side stop only: the thesis controller has no e-stop; a sweep in progress completes";
  return r;
}
BackendResult LegacyBackend::reset() { return set_state(DeviceStatus::disarmed, "reset"); }

std::string LegacyBackend::last_error() const {
  std::lock_guard lock(mu_);
  return last_error_;
}

std::unique_ptr<RobotBackend> make_legacy_backend(const std::string& device) {
  return std::make_unique<LegacyBackend>(device);
}

}  // namespace telearm::station
