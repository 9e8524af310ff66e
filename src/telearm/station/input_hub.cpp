#include "telearm/station/input_hub.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace telearm::station {

namespace {

// A device error's text, on a device's thread (publish is noexcept: out of memory gives "").
template <class... Args>
std::string say(fmt::format_string<Args...> f, Args&&... args) noexcept {
  try {
    return fmt::format(f, std::forward<Args>(args)...);
  } catch (...) {
    return {};
  }
}

}  // namespace

const char* to_string(InputSource s) noexcept {
  switch (s) {
    case InputSource::browser: return "browser";
    case InputSource::leader: return "leader";
    case InputSource::imu: return "imu";
    case InputSource::phone: return "phone";
  }
  return "?";
}

std::optional<InputSource> input_source_from(std::string_view name) noexcept {
  for (int i = 0; i < kInputSources; ++i)
    if (name == to_string(static_cast<InputSource>(i))) return static_cast<InputSource>(i);
  return std::nullopt;
}

class InputHub::DeviceSink final : public input::Sink {
 public:
  DeviceSink(InputHub& hub, InputSource source) : hub_(hub), source_(source) {}
  void joints(const input::JointSample& s) noexcept override { hub_.publish(source_, s); }
  void orientation(const input::OrientationSample& s) noexcept override { hub_.publish(source_, s); }
  void device_error(std::string_view what) noexcept override { hub_.refuse(source_, what); }

 private:
  InputHub& hub_;
  InputSource source_;
};

InputHub::InputHub(std::function<double()> clock_s) : clock_s_(std::move(clock_s)) {}

InputHub::~InputHub() { stop(); }

void InputHub::add_device(InputSource source, std::unique_ptr<input::InputDevice> device) {
  if (source != InputSource::leader && source != InputSource::imu)
    throw std::invalid_argument(fmt::format("input: a device can be the leader or the imu, not the {}", to_string(source)));
  if (started_) throw std::logic_error("input: devices are added before the station starts");
  devices_[index(source)] = std::move(device);
}

bool InputHub::available(InputSource source) const noexcept {
  return source == InputSource::browser || source == InputSource::phone || devices_[index(source)] != nullptr;
}

void InputHub::start() {
  for (int i = 0; i < kInputSources; ++i) {
    auto& d = devices_[static_cast<std::size_t>(i)];
    if (!d) continue;
    sinks_[static_cast<std::size_t>(i)] = std::make_unique<DeviceSink>(*this, static_cast<InputSource>(i));
    try {
      d->start(*sinks_[static_cast<std::size_t>(i)]);
    } catch (const std::exception& e) {
      stop();
      throw std::runtime_error(fmt::format("--{}: {}", to_string(static_cast<InputSource>(i)), e.what()));
    }
  }
  started_ = true;
}

void InputHub::stop() noexcept {
  for (auto& d : devices_)
    if (d) d->stop();
}

void InputHub::refuse(InputSource source, std::string_view what) noexcept {
  Slot& slot = slots_[index(source)];
  std::lock_guard lock(slot.writer_mu);
  ++slot.last.errors;
  const std::size_t n = std::min(what.size(), slot.last.last_error.size() - 1);
  std::copy_n(what.data(), n, slot.last.last_error.data());
  slot.last.last_error[n] = '\0';
  slot.value.store(slot.last);
}

void InputHub::publish(InputSource source, const input::JointSample& s) noexcept {
  if (s.count < 0 || s.count > kMaxDof) {
    refuse(source, say("the {}'s sample has {} joints (expected 0..{}): dropped", to_string(source), s.count, kMaxDof));
    return;
  }
  for (int i = 0; i < s.count; ++i)
    if (!std::isfinite(s.q[static_cast<std::size_t>(i)])) {
      refuse(source, say("the {}'s sample has joint {} = {} (expected a finite angle in rad): dropped", to_string(source), i,
                                 s.q[static_cast<std::size_t>(i)]));
      return;
    }
  if (s.has_gripper && !std::isfinite(s.gripper_open)) {
    refuse(source, say("the {}'s sample has a gripper opening of {} (expected 0..1): dropped", to_string(source), s.gripper_open));
    return;
  }
  Slot& slot = slots_[index(source)];
  std::unique_lock lock(slot.writer_mu);
  const double now = clock_s_();
  if (slot.last.joints && slot.last.t_s >= 0) {
    const double dt = now - slot.last.t_s;
    const double allowed = kMaxJointSpeedRadS * std::max(dt, kJumpMinIntervalS);
    const int n = std::min(s.count, slot.last.q.count);
    for (int i = 0; i < n; ++i) {
      const double d = std::abs(s.q[static_cast<std::size_t>(i)] - slot.last.q.q[static_cast<std::size_t>(i)]);
      if (d <= allowed) continue;
      ++slot.last.jumps;
      slot.last.jump_joint = i;
      slot.last.jump_rad = d;
      slot.last.jump_dt_s = dt;
      slot.value.store(slot.last);
      lock.unlock();
      refuse(source, say("the {}'s joint {} jumped {:.1f} deg in {:.0f} ms (faster than {:.0f} rad/s: a loose wire or a misread?): dropped",
                                 to_string(source), i, d * 180 / M_PI, dt * 1000, kMaxJointSpeedRadS));
      return;
    }
  }
  slot.last.t_s = now;
  ++slot.last.count;
  slot.last.joints = true;
  slot.last.q = s;
  slot.value.store(slot.last);
}

void InputHub::publish(InputSource source, const input::OrientationSample& s) noexcept {
  const Eigen::Vector4d c = s.q_ref_device.coeffs();
  if (!c.allFinite() || c.norm() < 1e-6) {
    refuse(source, say("the {}'s orientation ({}, {}, {}, {}) is not a rotation (expected a unit quaternion): dropped", to_string(source),
                               s.q_ref_device.w(), s.q_ref_device.x(), s.q_ref_device.y(), s.q_ref_device.z()));
    return;
  }
  const Eigen::Quaterniond q = s.q_ref_device.normalized();
  Slot& slot = slots_[index(source)];
  std::unique_lock lock(slot.writer_mu);
  const double now = clock_s_();
  if (!slot.last.joints && slot.last.t_s >= 0) {
    const double dt = now - slot.last.t_s;
    const Eigen::Quaterniond prev(slot.last.wxyz[0], slot.last.wxyz[1], slot.last.wxyz[2], slot.last.wxyz[3]);
    const double d = q.angularDistance(prev);
    if (d > kMaxTurnSpeedRadS * std::max(dt, kJumpMinIntervalS)) {
      ++slot.last.jumps;
      slot.last.jump_joint = -1;
      slot.last.jump_rad = d;
      slot.last.jump_dt_s = dt;
      slot.value.store(slot.last);
      lock.unlock();
      refuse(source, say("the {} turned {:.1f} deg in {:.0f} ms (faster than {:.0f} rad/s: a heading re-aligned or a misread?): dropped",
                                 to_string(source), d * 180 / M_PI, dt * 1000, kMaxTurnSpeedRadS));
      return;
    }
  }
  slot.last.t_s = now;
  ++slot.last.count;
  slot.last.joints = false;
  slot.last.wxyz = {q.w(), q.x(), q.y(), q.z()};
  slot.last.deadman = s.deadman;
  slot.last.sender_frame = s.sender_frame;
  slot.value.store(slot.last);
}

InputHub::Info InputHub::info(InputSource source) const {
  Info out;
  const auto& d = devices_[index(source)];
  if (d) {
    out.describe = d->describe();
    out.stats = d->stats();
  }
  const SourceSample s = latest(source);
  out.device_errors = s.errors;
  out.last_device_error = s.last_error.data();
  return out;
}

}  // namespace telearm::station
