#include "telearm/station/input_hub.hpp"

#include <fmt/format.h>

#include <stdexcept>

namespace telearm::station {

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
  void device_error(std::string_view what) noexcept override {
    Slot& slot = hub_.slots_[index(source_)];
    std::lock_guard lock(slot.info_mu);
    ++slot.errors;
    try {
      slot.last_error.assign(what);
    } catch (...) {  // out of memory: the count still tells
    }
  }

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

void InputHub::publish(InputSource source, const input::JointSample& s) noexcept {
  Slot& slot = slots_[index(source)];
  std::lock_guard lock(slot.writer_mu);
  slot.last.t_s = clock_s_();
  ++slot.last.count;
  slot.last.joints = true;
  slot.last.q = s;
  slot.value.store(slot.last);
}

void InputHub::publish(InputSource source, const input::OrientationSample& s) noexcept {
  Slot& slot = slots_[index(source)];
  std::lock_guard lock(slot.writer_mu);
  slot.last.t_s = clock_s_();
  ++slot.last.count;
  slot.last.joints = false;
  const Eigen::Quaterniond q = s.q_ref_device.normalized();
  slot.last.wxyz = {q.w(), q.x(), q.y(), q.z()};
  slot.last.deadman = s.deadman;
  slot.value.store(slot.last);
}

InputHub::Info InputHub::info(InputSource source) const {
  Info out;
  const auto& d = devices_[index(source)];
  if (d) {
    out.describe = d->describe();
    out.stats = d->stats();
  }
  const Slot& slot = slots_[index(source)];
  std::lock_guard lock(slot.info_mu);
  out.device_errors = slot.errors;
  out.last_device_error = slot.last_error;
  return out;
}

}  // namespace telearm::station
