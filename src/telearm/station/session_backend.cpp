// session_backend.cpp — RobotBackend over link::Session; see session_backend.hpp.
#include "telearm/station/session_backend.hpp"
#include "telearm/station/stallable_transport.hpp"

#include <algorithm>
#include <cmath>

namespace telearm::station {
namespace {

namespace proto = telearm::protocol;
using namespace std::chrono_literals;

DeviceStatus map_state(proto::DeviceState s) {
  switch (s) {
    case proto::DeviceState::kDisarmed: return DeviceStatus::disarmed;
    case proto::DeviceState::kArmed: return DeviceStatus::armed;
    case proto::DeviceState::kLinkLost: return DeviceStatus::link_lost;
    case proto::DeviceState::kEstop: return DeviceStatus::estop;
  }
  return DeviceStatus::disconnected;
}

// How often the sender rebuilds the status snapshot when nothing else wakes it. Telemetry comes
// at 20 Hz, so 10 ms adds at most half a period of lag.
constexpr auto kStatusRefresh = 10ms;

}  // namespace

SessionBackend::SessionBackend(std::string description, SessionDeviceOpener opener, link::SessionOptions options)
    : initial_description_(std::move(description)), opener_(std::move(opener)), options_(options) {}

SessionBackend::~SessionBackend() {
  {
    std::lock_guard lock(pending_mu_);
    stop_ = true;
  }
  pending_cv_.notify_all();
  if (sender_.joinable()) sender_.join();
  live_session_.store(nullptr);
  session_.reset();  // before the device it talks to
  device_ = SessionDevice{};
}

std::string SessionBackend::describe() const {
  return device_.description.empty() ? initial_description_ : device_.description;
}

void SessionBackend::connect(std::chrono::milliseconds timeout) {
  if (session_) throw BackendError(describe() + ": already connected");
  const auto deadline = link::Clock::now() + timeout;
  auto fail = [&](const std::string& why) {
    {
      std::lock_guard lock(status_mu_);
      connect_error_ = why;
    }
    throw BackendError(why);
  };
  SessionDevice dev;
  try {
    dev = opener_(timeout);
  } catch (const std::exception& e) {
    fail(initial_description_ + ": " + e.what());
  }
  auto open = dev.open;
  auto stalled = stalled_;
  auto session = std::make_unique<link::Session>(
      [open, stalled]() -> std::unique_ptr<link::Transport> {
        return std::make_unique<StallableTransport>(open(), stalled);
      },
      options_);
  link::DeviceInfo info;
  try {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - link::Clock::now());
    info = session->wait_connected(std::max(left, 1ms));
  } catch (const std::exception& e) {
    if (session->state() == link::LinkState::kIncompatible) {
      std::lock_guard lock(status_mu_);
      snapshot_.device = DeviceStatus::incompatible;  // another protocol version: stays so until a new connect()
    }
    session.reset();
    fail(dev.description + ": " + e.what());
  }
  device_pid_.store(dev.pid);
  device_ = std::move(dev);
  session_ = std::move(session);
  live_session_.store(session_.get());
  firmware_ = info.name + " " + std::to_string(info.fw_major) + "." + std::to_string(info.fw_minor) + "." +
              std::to_string(info.fw_patch);
  refresh_status();
  sender_ = std::thread([this] { sender_loop(); });
}

void SessionBackend::send_pulses(std::span<const double, kBackendChannels> pulses_us) noexcept {
  if (!armed_.load(std::memory_order_acquire)) {
    counters_.skipped.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  std::array<std::uint16_t, kBackendChannels> us{};
  for (std::size_t i = 0; i < us.size(); ++i) {
    const double v = pulses_us[i];
    if (!std::isfinite(v)) {  // never guess a pulse for NaN/inf: drop the whole target
      counters_.refused.fetch_add(1, std::memory_order_relaxed);
      return;
    }
    // The device clamps to its own limits (and reports it); here only what the wire can carry.
    us[i] = static_cast<std::uint16_t>(std::lround(std::clamp(v, 0.0, 65535.0)));
  }
  {
    std::lock_guard lock(pending_mu_);
    if (has_pending_) counters_.skipped.fetch_add(1, std::memory_order_relaxed);  // overwritten before it went out
    pending_us_ = us;
    has_pending_ = true;
  }
  pending_cv_.notify_one();
}

void SessionBackend::sender_loop() {
  auto last_refresh = link::Clock::now();
  for (;;) {
    std::array<std::uint16_t, kBackendChannels> target{};
    bool have = false;
    {
      std::unique_lock lock(pending_mu_);
      pending_cv_.wait_for(lock, kStatusRefresh, [this] { return stop_ || has_pending_; });
      if (stop_) return;
      if (has_pending_) {
        target = pending_us_;
        has_pending_ = false;
        have = true;
      }
    }
    if (have) {
      if (!armed_.load()) {
        counters_.skipped.fetch_add(1);  // disarmed (estop, watchdog, reconnection) after it was stored
      } else {
        proto::SetTargets t;
        t.count = kBackendChannels;
        for (int i = 0; i < kBackendChannels; ++i) t.target_us[i] = target[static_cast<std::size_t>(i)];
        counters_.sent.fetch_add(1);
        auto fut = session_->submit_targets(t);
        // One SET_TARGETS in flight: whatever arrives meanwhile overwrites the mailbox (latest
        // value). The I/O thread completes every future within max_tries; the bound is a guard.
        if (fut.wait_for(options_.command_timeout + 500ms) == std::future_status::ready) {
          const link::CommandResult r = fut.get();
          if (r.ok()) {
            clamp_mask_.store(r.ack_detail);
            std::lock_guard lock(status_mu_);
            acked_us_ = target;
            acked_at_ = link::Clock::now();
          } else {
            counters_.refused.fetch_add(1);
          }
        } else {
          counters_.refused.fetch_add(1);
        }
      }
    }
    const auto now = link::Clock::now();
    if (have || now - last_refresh >= kStatusRefresh) {
      refresh_status();
      last_refresh = now;
    }
  }
}

void SessionBackend::refresh_status() {
  BackendStatus s;
  const link::LinkState state = session_->state();
  const auto tel = session_->telemetry();
  s.generation = session_->generation();
  s.link = session_->stats();
  // session_->armed() is read outside refresh_mu_ (it takes the session's lock); a command that
  // started or was submitted since the epoch was read makes this reading stale, so it stores false.
  std::uint64_t epoch = 0;
  {
    std::lock_guard refresh_lock(refresh_mu_);
    epoch = disarm_epoch_;
  }
  bool armed = state == link::LinkState::kConnected && session_->armed();
  {
    std::lock_guard refresh_lock(refresh_mu_);
    armed = armed && disarming_ == 0 && disarm_epoch_ == epoch;
    armed_.store(armed, std::memory_order_release);
  }
  if (tel) {
    for (std::size_t i = 0; i < kBackendChannels; ++i) {
      s.commanded_us[i] = tel->telemetry.servo[i].commanded_us;
      s.current_us[i] = tel->telemetry.servo[i].current_us;
    }
    s.outputs_on = (tel->telemetry.flags & proto::kTelemetryFlagOutputsOn) != 0;
    s.telemetry_age_s = std::chrono::duration<double>(link::Clock::now() - tel->received).count();
  }
  switch (state) {
    case link::LinkState::kIncompatible: s.device = DeviceStatus::incompatible; break;
    case link::LinkState::kConnecting:
    case link::LinkState::kClosed: s.device = DeviceStatus::disconnected; break;
    case link::LinkState::kConnected:
      // Telemetry from an earlier connection says nothing about now; until this connection's
      // first one arrives the session's own view holds (it disarmed on connecting).
      if (tel && tel->generation == s.generation) {
        s.device = map_state(tel->telemetry.state);
      } else {
        s.device = armed ? DeviceStatus::armed : DeviceStatus::disarmed;
      }
      break;
  }
  if (s.device == DeviceStatus::disconnected || s.device == DeviceStatus::incompatible) s.outputs_on = false;
  // Counters, clamp mask and the last ACK are not kept here: status() adds them live.
  std::lock_guard lock(status_mu_);
  snapshot_ = s;
}

BackendStatus SessionBackend::status() const {
  std::lock_guard lock(status_mu_);
  BackendStatus s = snapshot_;
  // The link state is live too: a hang-up shows at once, whatever the sender is doing (the
  // snapshot is rebuilt by the sender, which may be waiting on a target's reply).
  if (const link::Session* session = live_session_.load()) {
    const link::LinkState state = session->state();  // an atomic load: no lock, no allocation
    if (state != link::LinkState::kConnected) {
      s.device = state == link::LinkState::kIncompatible ? DeviceStatus::incompatible : DeviceStatus::disconnected;
      s.outputs_on = false;
    }
  }
  // The counters are live (the snapshot may be up to kStatusRefresh old).
  counters_.copy_to(s);
  s.last_clamp_mask = clamp_mask_.load();
  s.acked_us = acked_us_;
  s.acked_at = acked_at_;
  return s;
}

BackendResult SessionBackend::run_command(link::proto::MsgType type, const char* what) {
  if (!session_) return {false, std::string(what) + ": not connected (call connect() first)"};
  if (type != proto::MsgType::kArm && type != proto::MsgType::kDisarm && type != proto::MsgType::kEstop &&
      type != proto::MsgType::kReset)
    return {false, std::string(what) + ": not a backend command"};
  link::CommandResult r;
  if (type == proto::MsgType::kArm) {
    r = session_->arm();  // the session marks itself armed only on this connection's ACK
  } else {
    {
      // From here until the session has the command, no refresh_status may store armed_ = true
      // from a session.armed() read before it (the session clears it when the command is
      // submitted, before any wait for the link or a window slot).
      std::lock_guard refresh_lock(refresh_mu_);
      ++disarming_;
      ++disarm_epoch_;
      armed_.store(false);
      {
        std::lock_guard lock(pending_mu_);
        if (has_pending_) counters_.skipped.fetch_add(1);  // a target stored before this command must not follow it
        has_pending_ = false;
      }
    }
    // Not under refresh_mu_: DISARM and RESET may wait here for a window slot (bounded), and an
    // ESTOP from another thread must not wait for them. ESTOP itself never waits for a slot.
    std::future<link::CommandResult> fut = session_->submit(type);
    {
      std::lock_guard refresh_lock(refresh_mu_);
      --disarming_;
      ++disarm_epoch_;
    }
    if (fut.wait_for(options_.command_timeout + 500ms) == std::future_status::ready) {
      r = fut.get();
    } else {
      r.status = link::CommandResult::Status::kTimeout;
      r.message = "no outcome within " + std::to_string((options_.command_timeout + 500ms).count()) + " ms";
    }
  }
  refresh_status();
  if (r.ok()) return {true, {}};
  std::string message = what;
  message += ": ";
  message += r.message;
  return {false, message};
}

BackendResult SessionBackend::arm() { return run_command(proto::MsgType::kArm, "arm"); }
BackendResult SessionBackend::disarm() { return run_command(proto::MsgType::kDisarm, "disarm"); }
// Straight to the session from this thread: it is written before any target the sender has not
// yet submitted, and the sender stops forwarding first (run_command clears armed_).
BackendResult SessionBackend::estop() { return run_command(proto::MsgType::kEstop, "estop"); }
BackendResult SessionBackend::reset() { return run_command(proto::MsgType::kReset, "reset"); }

std::string SessionBackend::last_error() const {
  if (session_) return session_->last_error();
  std::lock_guard lock(status_mu_);
  return connect_error_;
}

std::string SessionBackend::firmware() const { return firmware_; }

void SessionBackend::drop_link() {
  if (session_) session_->drop_connection("test hook: link dropped");
}

void SessionBackend::stall_link(bool stalled) { stalled_->store(stalled); }

}  // namespace telearm::station
