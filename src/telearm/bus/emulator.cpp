// emulator.cpp — emulated servos, their instruction handling, faults and the fd server (see the header).
#include "telearm/bus/emulator.hpp"

#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <stdexcept>

namespace telearm::bus {

namespace {

constexpr double kByteTimeS = 10e-6;  // 1 Mbps, 10 bits a byte
constexpr double kReturnDelayUnitS = 2e-6;
// Dynamixel Profile_Velocity unit: 0.229 rev/min.
constexpr double kDxlVelocityUnitTicksPerS = 0.229 / 60.0 * 4096.0;

std::vector<std::uint8_t> value_bytes(const ModelInfo& m, const Register& r, std::uint32_t raw) {
  return m.protocol == Protocol::feetech ? feetech::encode_value(raw, r.size, m.endian)
                                         : dynamixel::encode_value(raw, r.size);
}

std::uint32_t raw_at(const ModelInfo& m, const std::vector<std::uint8_t>& memory, const Register& r) {
  const std::span<const std::uint8_t> bytes(memory.data() + r.address, r.size);
  return m.protocol == Protocol::feetech ? feetech::decode_value(bytes, m.endian) : dynamixel::decode_value(bytes);
}

std::uint16_t le16(std::span<const std::uint8_t> p, std::size_t at) {
  return static_cast<std::uint16_t>(p[at] | (p[at + 1] << 8u));
}

}  // namespace

// ---- EmulatedServo ----

EmulatedServo::EmulatedServo(const ModelInfo& model, std::uint8_t id, double position_ticks)
    : model_(model), memory_(model.memory_size, 0), actual_ticks_(position_ticks) {
  for (const Register& r : model_.registers) store(r, r.initial);
  store(model_.require("ID"), id);
  kept_eeprom_ = memory_;
  // A servo powers up holding where it is: the goal is the present position.
  refresh_feedback(0.0);
  store(model_.require("Goal_Position"), get("Present_Position"));
}

std::uint8_t EmulatedServo::id() const { return static_cast<std::uint8_t>(get("ID")); }

void EmulatedServo::store(const Register& r, std::int64_t value) {
  const auto bytes = value_bytes(model_, r, encode_register(r, value));
  std::copy(bytes.begin(), bytes.end(), memory_.begin() + r.address);
}

std::int64_t EmulatedServo::get(std::string_view name) const {
  const Register& r = model_.require(name);
  return decode_register(r, raw_at(model_, memory_, r));
}

void EmulatedServo::poke(std::string_view name, std::int64_t value) { store(model_.require(name), value); }

void EmulatedServo::set_position(double ticks) {
  actual_ticks_ = ticks;
  refresh_feedback(0.0);
}

std::int64_t EmulatedServo::offset() const { return get("Homing_Offset"); }

std::uint8_t EmulatedServo::write(std::uint16_t address, std::span<const std::uint8_t> data) {
  using dynamixel::ErrorNumber;
  const bool dxl = model_.protocol == Protocol::dynamixel;
  if (static_cast<std::size_t>(address) + data.size() > memory_.size())
    return dxl ? static_cast<std::uint8_t>(ErrorNumber::access) : 0;
  // Walk the registers the write covers; Dynamixel takes whole registers only, all or nothing.
  std::vector<std::pair<const Register*, std::uint32_t>> updates;
  std::size_t at = 0;
  while (at < data.size()) {
    const auto addr = static_cast<std::uint16_t>(address + at);
    const Register* r = model_.at(addr);
    if (!r) {
      if (dxl) return static_cast<std::uint8_t>(ErrorNumber::access);
      ++at;  // Feetech: a byte nobody owns is dropped
      continue;
    }
    if (at + r->size > data.size()) {
      if (dxl) return static_cast<std::uint8_t>(ErrorNumber::data_length);
      break;
    }
    const auto raw = model_.protocol == Protocol::feetech
                         ? feetech::decode_value(data.subspan(at, r->size), model_.endian)
                         : dynamixel::decode_value(data.subspan(at, r->size));
    at += r->size;
    if (r->access == Access::read_only) {
      if (dxl) return static_cast<std::uint8_t>(ErrorNumber::access);
      continue;
    }
    if (dxl && r->area == Area::eeprom && get("Torque_Enable") != 0) return static_cast<std::uint8_t>(ErrorNumber::access);
    const std::int64_t v = decode_register(*r, raw);
    if (v < r->min || v > r->max) {
      if (dxl) return static_cast<std::uint8_t>(ErrorNumber::data_range);
      continue;
    }
    if (dxl && r->name == "Goal_Position" && get("Operating_Mode") == 3 &&
        (v < get("Min_Position_Limit") || v > get("Max_Position_Limit")))
      return static_cast<std::uint8_t>(ErrorNumber::data_limit);
    updates.emplace_back(r, raw);
  }
  const bool keep = model_.protocol == Protocol::feetech && get("Lock") == 0;
  for (const auto& [r, raw] : updates) {
    const auto bytes = value_bytes(model_, *r, raw);
    std::copy(bytes.begin(), bytes.end(), memory_.begin() + r->address);
    // Feetech: an EEPROM value written while unlocked is kept over a power cycle; Dynamixel
    // keeps every EEPROM write (it only accepts them with torque off).
    if (r->area == Area::eeprom && (keep || dxl))
      std::copy(bytes.begin(), bytes.end(), kept_eeprom_.begin() + r->address);
  }
  return 0;
}

std::uint8_t EmulatedServo::read(std::uint16_t address, std::uint16_t size, std::vector<std::uint8_t>& out) const {
  if (static_cast<std::size_t>(address) + size > memory_.size()) {
    if (model_.protocol == Protocol::dynamixel) return static_cast<std::uint8_t>(dynamixel::ErrorNumber::access);
    out.assign(size, 0);  // Feetech: beyond the table reads as zeros
    for (std::size_t i = 0; i < size && address + i < memory_.size(); ++i) out[i] = memory_[address + i];
    return 0;
  }
  out.assign(memory_.begin() + address, memory_.begin() + address + size);
  return 0;
}

void EmulatedServo::step(double dt_s, double time_constant_s) {
  realtime_ms_ = std::fmod(realtime_ms_ + dt_s * 1000.0, 32768.0);
  double velocity = 0.0;
  const bool feetech = model_.protocol == Protocol::feetech;
  const double goal_actual = feetech ? static_cast<double>(get("Goal_Position") + offset())
                                     : static_cast<double>(get("Goal_Position") - offset());
  if (get("Torque_Enable") != 0 && dt_s > 0.0) {
    double vmax = model_.max_speed_ticks_per_s;
    if (feetech) {
      const auto speed = std::llabs(get("Goal_Velocity"));
      if (speed > 0) vmax = std::min(vmax, static_cast<double>(speed));
    } else {
      const auto profile = get("Profile_Velocity");
      if (profile > 0) vmax = std::min(vmax, profile * kDxlVelocityUnitTicksPerS);
    }
    const double error = goal_actual - actual_ticks_;
    // First order toward the goal, never faster than vmax; exact for a pure first order when
    // the rate limit is not reached.
    double step = time_constant_s > 0.0 ? error * (1.0 - std::exp(-dt_s / time_constant_s)) : error;
    step = std::clamp(step, -vmax * dt_s, vmax * dt_s);
    if (std::fabs(error) < 0.5) step = error;  // settles on the tick
    actual_ticks_ += step;
    velocity = step / dt_s;
  }
  refresh_feedback(velocity);
  const bool moving = std::fabs(goal_actual - actual_ticks_) >= 1.0;
  poke("Moving", moving ? 1 : 0);
}

void EmulatedServo::refresh_feedback(double velocity_ticks_per_s) {
  const auto rounded = static_cast<std::int64_t>(std::llround(actual_ticks_));
  if (model_.protocol == Protocol::feetech) {
    // Single-turn feedback (Phase bit 4 clear, as LeRobot sets it): Present = Actual − Offset, in 0..4095.
    const std::int64_t present = ((rounded - offset()) % 4096 + 4096) % 4096;
    poke("Present_Position", present);
    poke("Present_Velocity", std::clamp<std::int64_t>(std::llround(velocity_ticks_per_s), -32767, 32767));
  } else {
    poke("Present_Position", rounded + offset());
    poke("Present_Velocity", std::llround(velocity_ticks_per_s / kDxlVelocityUnitTicksPerS));
    poke("Realtime_Tick", static_cast<std::int64_t>(realtime_ms_));
  }
}

void EmulatedServo::power_cycle() {
  std::vector<std::uint8_t> fresh(memory_.size(), 0);
  memory_.swap(fresh);
  for (const Register& r : model_.registers)
    if (r.area == Area::ram) store(r, r.initial);
  for (const Register& r : model_.registers)
    if (r.area == Area::eeprom) std::copy_n(kept_eeprom_.begin() + r.address, r.size, memory_.begin() + r.address);
  registered.reset();
  refresh_feedback(0.0);
  store(model_.require("Goal_Position"), get("Present_Position"));
}

// ---- BusEmulator ----

BusEmulator::BusEmulator(EmulatorOptions options)
    : options_(std::move(options)), model_(require_model(options_.model)), rng_(options_.seed) {
  if (model_.protocol != options_.protocol)
    throw std::invalid_argument("model " + std::string(model_.name) + " speaks " +
                                std::string(protocol_name(model_.protocol)) + ", not " +
                                std::string(protocol_name(options_.protocol)));
  if (options_.ids.empty()) throw std::invalid_argument("bus emulator: no servo ids (expected at least one)");
  const int max_id = options_.protocol == Protocol::feetech ? feetech::kMaxId : dynamixel::kMaxId;
  for (std::size_t i = 0; i < options_.ids.size(); ++i) {
    if (options_.ids[i] > max_id)
      throw std::invalid_argument("bus emulator: id " + std::to_string(options_.ids[i]) + " (expected 0.." +
                                  std::to_string(max_id) + ")");
    for (std::size_t j = 0; j < i; ++j)
      if (options_.ids[j] == options_.ids[i])
        throw std::invalid_argument("bus emulator: id " + std::to_string(options_.ids[i]) + " given twice");
  }
  for (const double p : {options_.drop_probability, options_.corrupt_probability})
    if (!(p >= 0.0 && p <= 1.0))
      throw std::invalid_argument("bus emulator: probability " + std::to_string(p) + " (expected 0..1)");
  if (options_.late_ms < 0) throw std::invalid_argument("bus emulator: late_ms must be >= 0");
  servos_.reserve(options_.ids.size());
  for (const auto id : options_.ids) servos_.emplace_back(model_, id, options_.initial_position_ticks);
}

EmulatedServo* BusEmulator::find(std::uint8_t id) {
  for (auto& s : servos_)
    if (s.id() == id) return &s;
  return nullptr;
}

const EmulatedServo& BusEmulator::require(std::uint8_t id) const {
  for (const auto& s : servos_)
    if (s.id() == id) return s;
  throw std::invalid_argument("bus emulator: no servo with id " + std::to_string(id));
}

void BusEmulator::advance(Clock::time_point now) {
  if (last_step_ && now > *last_step_) {
    const double dt = std::chrono::duration<double>(now - *last_step_).count();
    for (auto& s : servos_) s.step(dt, options_.time_constant_s);
  }
  if (!last_step_ || now > *last_step_) last_step_ = now;
}

void BusEmulator::reply(EmulatedServo& servo, std::uint8_t error, std::span<const std::uint8_t> data,
                        Clock::time_point now) {
  const std::uint8_t id = servo.id();
  if (options_.silent_id && *options_.silent_id == id) {
    ++stats_.silenced;
    return;
  }
  if (const auto it = options_.error_bits.find(id); it != options_.error_bits.end()) error |= it->second;
  std::vector<std::uint8_t> bytes = options_.protocol == Protocol::feetech ? feetech::encode_status(id, error, data)
                                                                           : dynamixel::encode_status(id, error, data);
  // Servos answer one after the other: each waits for the bus and then its return delay.
  const auto delay = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
      servo.get("Return_Delay_Time") * kReturnDelayUnitS + static_cast<double>(bytes.size()) * kByteTimeS));
  const auto start = std::max(now, bus_free_);
  bus_free_ = start + delay;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  if (options_.drop_probability > 0.0 && u(rng_) < options_.drop_probability) {
    ++stats_.dropped;
    return;
  }
  if (options_.corrupt_probability > 0.0 && u(rng_) < options_.corrupt_probability) {
    const std::size_t at = std::uniform_int_distribution<std::size_t>(0, bytes.size() - 1)(rng_);
    bytes[at] ^= static_cast<std::uint8_t>(1u << std::uniform_int_distribution<unsigned>(0, 7)(rng_));
    ++stats_.corrupted;
  }
  ++stats_.replies;
  queue_.push_back({bus_free_ + std::chrono::milliseconds(options_.late_ms), std::move(bytes)});
}

void BusEmulator::handle_feetech(const feetech::Packet& p, Clock::time_point now) {
  using I = feetech::Instruction;
  const bool broadcast = p.id == feetech::kBroadcastId;
  const auto targets = [&]() {
    std::vector<EmulatedServo*> out;
    if (broadcast) {
      for (auto& s : servos_) out.push_back(&s);
    } else if (EmulatedServo* s = find(p.id)) {
      out.push_back(s);
    }
    return out;
  };
  // Response_Status_Level 0: only READ and PING are answered.
  const auto answers_writes = [](EmulatedServo& s) { return s.get("Response_Status_Level") != 0; };
  switch (static_cast<I>(p.code)) {
    case I::ping:
      for (EmulatedServo* s : targets()) reply(*s, 0, {}, now);
      break;
    case I::read: {
      if (broadcast || p.params.size() != 2) break;
      for (EmulatedServo* s : targets()) {
        std::vector<std::uint8_t> data;
        s->read(p.params[0], p.params[1], data);
        reply(*s, 0, data, now);
      }
      break;
    }
    case I::write:
    case I::reg_write: {
      if (p.params.empty()) break;
      const std::span<const std::uint8_t> data(p.params.data() + 1, p.params.size() - 1);
      for (EmulatedServo* s : targets()) {
        if (static_cast<I>(p.code) == I::write)
          s->write(p.params[0], data);
        else
          s->registered = std::make_pair(std::uint16_t{p.params[0]}, std::vector<std::uint8_t>(data.begin(), data.end()));
        if (!broadcast && answers_writes(*s)) reply(*s, 0, {}, now);
      }
      break;
    }
    case I::action:
      for (EmulatedServo* s : targets()) {
        if (s->registered) s->write(s->registered->first, s->registered->second);
        s->registered.reset();
        if (!broadcast && answers_writes(*s)) reply(*s, 0, {}, now);
      }
      break;
    case I::sync_read: {
      if (!broadcast || p.params.size() < 2) break;
      for (std::size_t i = 2; i < p.params.size(); ++i) {
        if (EmulatedServo* s = find(p.params[i])) {
          std::vector<std::uint8_t> data;
          s->read(p.params[0], p.params[1], data);
          reply(*s, 0, data, now);
        }
      }
      break;
    }
    case I::sync_write: {
      if (!broadcast || p.params.size() < 2) break;
      const std::size_t size = p.params[1];
      for (std::size_t at = 2; at + 1 + size <= p.params.size(); at += 1 + size)
        if (EmulatedServo* s = find(p.params[at]))
          s->write(p.params[0], std::span<const std::uint8_t>(p.params.data() + at + 1, size));
      break;
    }
    default: break;  // unknown instruction: a Feetech servo stays silent
  }
}

void BusEmulator::handle_dynamixel(const dynamixel::Packet& p, Clock::time_point now) {
  using I = dynamixel::Instruction;
  using E = dynamixel::ErrorNumber;
  const bool broadcast = p.id == dynamixel::kBroadcastId;
  const std::span<const std::uint8_t> q(p.params);
  // Status_Return_Level: 0 answers PING only, 1 also READ, 2 everything.
  const auto status = [&](EmulatedServo& s, I kind, std::uint8_t error, std::span<const std::uint8_t> data) {
    const auto level = s.get("Status_Return_Level");
    if (kind != I::ping && level == 0) return;
    if (kind != I::ping && kind != I::read && kind != I::sync_read && kind != I::bulk_read && level < 2) return;
    reply(s, error, data, now);
  };
  const auto read_reply = [&](EmulatedServo& s, I kind, std::uint16_t address, std::uint16_t size) {
    std::vector<std::uint8_t> data;
    const std::uint8_t error = s.read(address, size, data);
    status(s, kind, error, error ? std::span<const std::uint8_t>() : std::span<const std::uint8_t>(data));
  };
  const auto kind = static_cast<I>(p.instruction);
  if (kind == I::ping) {
    for (auto& s : servos_) {
      if (!broadcast && s.id() != p.id) continue;
      const auto model = s.get("Model_Number");
      const std::uint8_t data[] = {static_cast<std::uint8_t>(model & 0xFF), static_cast<std::uint8_t>(model >> 8),
                                   static_cast<std::uint8_t>(s.get("Firmware_Version"))};
      status(s, I::ping, 0, data);
    }
    return;
  }
  if (kind == I::sync_read || kind == I::sync_write) {
    if (!broadcast || q.size() < 4) return;
    const std::uint16_t address = le16(q, 0);
    const std::uint16_t size = le16(q, 2);
    if (kind == I::sync_read) {
      for (std::size_t i = 4; i < q.size(); ++i)
        if (EmulatedServo* s = find(q[i])) read_reply(*s, kind, address, size);
    } else {
      for (std::size_t at = 4; at + 1 + size <= q.size(); at += 1u + size)
        if (EmulatedServo* s = find(q[at])) s->write(address, q.subspan(at + 1, size));
    }
    return;
  }
  if (kind == I::bulk_read) {
    if (!broadcast) return;
    for (std::size_t at = 0; at + 5 <= q.size(); at += 5)
      if (EmulatedServo* s = find(q[at])) read_reply(*s, kind, le16(q, at + 1), le16(q, at + 3));
    return;
  }
  if (kind == I::bulk_write) {
    if (!broadcast) return;
    for (std::size_t at = 0; at + 5 <= q.size();) {
      const std::uint16_t size = le16(q, at + 3);
      if (at + 5 + size > q.size()) break;
      if (EmulatedServo* s = find(q[at])) s->write(le16(q, at + 1), q.subspan(at + 5, size));
      at += 5u + size;
    }
    return;
  }
  std::vector<EmulatedServo*> targets;
  if (broadcast) {
    for (auto& s : servos_) targets.push_back(&s);
  } else if (EmulatedServo* s = find(p.id)) {
    targets.push_back(s);
  }
  for (EmulatedServo* s : targets) {
    std::uint8_t error = 0;
    switch (kind) {
      case I::read:
        if (broadcast) break;
        if (q.size() != 4) {
          status(*s, kind, static_cast<std::uint8_t>(E::data_length), {});
        } else {
          read_reply(*s, kind, le16(q, 0), le16(q, 2));
        }
        continue;
      case I::write:
        error = q.size() < 3 ? static_cast<std::uint8_t>(E::data_length) : s->write(le16(q, 0), q.subspan(2));
        break;
      case I::reg_write:
        if (q.size() < 3) {
          error = static_cast<std::uint8_t>(E::data_length);
        } else {
          s->registered = std::make_pair(le16(q, 0), std::vector<std::uint8_t>(q.begin() + 2, q.end()));
          s->poke("Registered_Instruction", 1);
        }
        break;
      case I::action:
        if (s->registered) {
          error = s->write(s->registered->first, s->registered->second);
          s->registered.reset();
          s->poke("Registered_Instruction", 0);
        } else {
          error = static_cast<std::uint8_t>(E::instruction);  // Action without Reg Write
        }
        break;
      case I::reboot: s->reboot(); break;
      default: error = static_cast<std::uint8_t>(E::instruction); break;
    }
    if (!broadcast) status(*s, kind, error, {});
  }
}

void BusEmulator::receive(std::span<const std::uint8_t> bytes, Clock::time_point now) {
  std::lock_guard lock(mutex_);
  advance(now);
  if (options_.protocol == Protocol::feetech) {
    feetech_parser_.feed(bytes);
    while (auto e = feetech_parser_.next()) {
      if (e->kind != feetech::PacketParser::Kind::packet) {
        ++stats_.bad_instructions;  // a Feetech servo ignores a packet that fails its checksum
        continue;
      }
      ++stats_.instructions;
      handle_feetech(e->packet, now);
    }
  } else {
    dynamixel_parser_.feed(bytes);
    while (auto e = dynamixel_parser_.next()) {
      if (e->kind != dynamixel::PacketParser::Kind::packet) {
        ++stats_.bad_instructions;
        // The addressed device reports the CRC error (if the ID byte itself survived).
        if (EmulatedServo* s = find(e->packet.id)) reply(*s, static_cast<std::uint8_t>(dynamixel::ErrorNumber::crc), {}, now);
        continue;
      }
      ++stats_.instructions;
      handle_dynamixel(e->packet, now);
    }
  }
}

std::vector<std::uint8_t> BusEmulator::take_due(Clock::time_point now) {
  std::lock_guard lock(mutex_);
  advance(now);
  std::vector<std::uint8_t> out;
  // Replies stay in the order they were queued (a late one holds back those behind it, as on a
  // real bus where a servo answering late delays the next).
  std::size_t n = 0;
  while (n < queue_.size() && queue_[n].due <= now) {
    out.insert(out.end(), queue_[n].bytes.begin(), queue_[n].bytes.end());
    ++n;
  }
  queue_.erase(queue_.begin(), queue_.begin() + static_cast<std::ptrdiff_t>(n));
  return out;
}

std::optional<BusEmulator::Clock::time_point> BusEmulator::next_due() const {
  std::lock_guard lock(mutex_);
  if (queue_.empty()) return std::nullopt;
  return queue_.front().due;
}

std::int64_t BusEmulator::get(std::uint8_t id, std::string_view name) const {
  std::lock_guard lock(mutex_);
  return require(id).get(name);
}

void BusEmulator::poke(std::uint8_t id, std::string_view name, std::int64_t value) {
  std::lock_guard lock(mutex_);
  const_cast<EmulatedServo&>(require(id)).poke(name, value);
}

void BusEmulator::set_position(std::uint8_t id, double ticks) {
  std::lock_guard lock(mutex_);
  const_cast<EmulatedServo&>(require(id)).set_position(ticks);
}

void BusEmulator::set_present_position(std::uint8_t id, std::int64_t present_ticks) {
  std::lock_guard lock(mutex_);
  auto& s = const_cast<EmulatedServo&>(require(id));
  if (s.get("Torque_Enable") != 0)
    throw std::invalid_argument("bus emulator: servo id " + std::to_string(id) +
                                " has torque on: its own position model holds the horn (expected Torque_Enable 0 to move it "
                                "by hand)");
  const bool feetech = model_.protocol == Protocol::feetech;
  const Register& present = model_.require("Present_Position");
  const std::int64_t lo = feetech ? 0 : present.min, hi = feetech ? 4095 : present.max;
  if (present_ticks < lo || present_ticks > hi)
    throw std::invalid_argument("bus emulator: Present_Position " + std::to_string(present_ticks) + " for servo id " +
                                std::to_string(id) + " (expected " + std::to_string(lo) + ".." + std::to_string(hi) + ")");
  // The inverse of refresh_feedback: Feetech Present = Actual - Offset, Dynamixel Present = Actual + Offset.
  const auto offset = static_cast<double>(s.get("Homing_Offset"));
  s.set_position(feetech ? static_cast<double>(present_ticks) + offset : static_cast<double>(present_ticks) - offset);
}

void BusEmulator::power_cycle() {
  std::lock_guard lock(mutex_);
  for (auto& s : servos_) s.power_cycle();
}

void BusEmulator::set_faults(const EmulatorOptions& faults) {
  for (const double p : {faults.drop_probability, faults.corrupt_probability})
    if (!(p >= 0.0 && p <= 1.0))
      throw std::invalid_argument("bus emulator: probability " + std::to_string(p) + " (expected 0..1)");
  if (faults.late_ms < 0) throw std::invalid_argument("bus emulator: late_ms must be >= 0");
  std::lock_guard lock(mutex_);
  options_.drop_probability = faults.drop_probability;
  options_.corrupt_probability = faults.corrupt_probability;
  options_.late_ms = faults.late_ms;
  options_.silent_id = faults.silent_id;
  options_.error_bits = faults.error_bits;
}

BusEmulator::Stats BusEmulator::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

// ---- EmulatorServer ----

EmulatorServer::EmulatorServer(BusEmulator& emulator, int fd) : emulator_(emulator), fd_(fd) {
  thread_ = std::thread([this] { serve(emulator_, fd_, stop_); });
}

EmulatorServer::~EmulatorServer() { stop(); }

void EmulatorServer::stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void EmulatorServer::serve(BusEmulator& emulator, int fd, const std::atomic<bool>& stop) {
  using Clock = BusEmulator::Clock;
  std::vector<std::uint8_t> buf(1024);
  while (!stop) {
    // Wake for host bytes, for the next reply that falls due, and at least every 10 ms (motion,
    // the stop flag).
    int timeout_ms = 10;
    if (const auto due = emulator.next_due()) {
      const auto left = std::chrono::ceil<std::chrono::milliseconds>(*due - Clock::now()).count();
      timeout_ms = static_cast<int>(std::clamp<long long>(left, 0, 10));
    }
    pollfd pfd{fd, POLLIN, 0};
    const int r = ::poll(&pfd, 1, timeout_ms);
    if (r < 0 && errno != EINTR) return;
    if (r > 0 && (pfd.revents & POLLIN)) {
      const ssize_t n = ::read(fd, buf.data(), buf.size());
      if (n > 0) emulator.receive(std::span<const std::uint8_t>(buf.data(), static_cast<std::size_t>(n)), Clock::now());
      else if (n == 0) return;  // a socket peer closed
    } else if (r > 0 && (pfd.revents & (POLLHUP | POLLERR))) {
      // A pty master with no host on the slave: nobody to hear replies; wait for one to open it.
      ::poll(nullptr, 0, 10);
      (void)emulator.take_due(Clock::now());
      continue;
    }
    const std::vector<std::uint8_t> out = emulator.take_due(Clock::now());
    std::size_t done = 0;
    while (done < out.size() && !stop) {
      const ssize_t n = ::write(fd, out.data() + done, out.size() - done);
      if (n > 0) {
        done += static_cast<std::size_t>(n);
      } else if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
        pollfd w{fd, POLLOUT, 0};
        ::poll(&w, 1, 10);
      } else {
        break;  // the host went away mid-reply; what it missed is lost, as on a real bus
      }
    }
  }
}

}  // namespace telearm::bus
