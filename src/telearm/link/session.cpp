// session.cpp — protocol v1 session: handshake, request/reply matching, retransmission,
// heartbeat, telemetry, statistics and reconnection. See session.hpp for the contract.
#include "telearm/link/session.hpp"

#include <algorithm>
#include <cstring>

namespace telearm::link {
namespace {

constexpr std::size_t kRttWindow = 4096;
constexpr std::chrono::milliseconds kIoPoll{5};  // read timeout: granularity of timers

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

std::string type_name(proto::MsgType t) {
  switch (t) {
    case proto::MsgType::kIdentify: return "IDENTIFY";
    case proto::MsgType::kHeartbeat: return "HEARTBEAT";
    case proto::MsgType::kSetTargets: return "SET_TARGETS";
    case proto::MsgType::kArm: return "ARM";
    case proto::MsgType::kDisarm: return "DISARM";
    case proto::MsgType::kEstop: return "ESTOP";
    case proto::MsgType::kReset: return "RESET";
    case proto::MsgType::kConfigGet: return "CONFIG_GET";
    case proto::MsgType::kConfigSet: return "CONFIG_SET";
    default: return "type 0x" + std::to_string(static_cast<unsigned>(t));
  }
}

std::future<CommandResult> ready(CommandResult r) {
  std::promise<CommandResult> p;
  p.set_value(std::move(r));
  return p.get_future();
}

}  // namespace

std::string to_string(proto::DeviceState s) {
  switch (s) {
    case proto::DeviceState::kDisarmed: return "DISARMED";
    case proto::DeviceState::kArmed: return "ARMED";
    case proto::DeviceState::kLinkLost: return "LINK_LOST";
    case proto::DeviceState::kEstop: return "ESTOP";
  }
  return "state " + std::to_string(static_cast<unsigned>(s));
}

std::string to_string(proto::NackReason r) {
  switch (r) {
    case proto::NackReason::kCrc: return "crc";
    case proto::NackReason::kLength: return "length";
    case proto::NackReason::kRange: return "range";
    case proto::NackReason::kState: return "state";
    case proto::NackReason::kVersion: return "version";
    case proto::NackReason::kUnknownType: return "unknown type";
    case proto::NackReason::kStorage: return "storage";
  }
  return "reason " + std::to_string(static_cast<unsigned>(r));
}

std::string to_string(LinkState s) {
  switch (s) {
    case LinkState::kConnecting: return "connecting";
    case LinkState::kConnected: return "connected";
    case LinkState::kIncompatible: return "incompatible";
    case LinkState::kClosed: return "closed";
  }
  return "?";
}

Session::Session(TransportFactory open, SessionOptions options) : open_(std::move(open)), opt_(options) {
  rtt_ring_.reserve(kRttWindow);
  io_ = std::thread([this] { io_loop(); });
}

Session::~Session() {
  {
    std::lock_guard lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (io_.joinable()) io_.join();
}

// ---- public API -------------------------------------------------------------------------------

DeviceInfo Session::wait_connected(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mu_);
  cv_.wait_for(lock, timeout, [&] { return state_ == LinkState::kConnected || state_ == LinkState::kIncompatible; });
  if (state_ == LinkState::kIncompatible) throw LinkError(last_error_);
  if (state_ != LinkState::kConnected)
    throw LinkError("no protocol v1 device answered within " + std::to_string(timeout.count()) + " ms" +
                    (last_error_.empty() ? std::string() : " (last error: " + last_error_ + ")") +
                    "; check the device path, that the firmware is flashed, and the baud rate (115200)");
  return *device_;
}

std::future<CommandResult> Session::submit_targets(const proto::SetTargets& targets) {
  if (targets.count == 0 || targets.count > proto::kServoCount) {
    CommandResult r;
    r.status = CommandResult::Status::kRefused;
    r.type = proto::MsgType::kSetTargets;
    r.message = "SET_TARGETS needs 1.." + std::to_string(proto::kServoCount) + " servos, got " +
                std::to_string(targets.count);
    return ready(std::move(r));
  }
  std::unique_lock lock(mu_);
  return enqueue(proto::MsgType::kSetTargets,
                 [&](std::uint8_t seq, std::uint8_t* out) { return proto::encode(targets, seq, out, proto::kMaxFrameSize); },
                 false, lock);
}

std::future<CommandResult> Session::submit(proto::MsgType type) {
  std::unique_lock lock(mu_);
  auto encode_empty = [type](std::uint8_t seq, std::uint8_t* out) -> std::size_t {
    switch (type) {
      case proto::MsgType::kHeartbeat: return proto::encode(proto::Heartbeat{}, seq, out, proto::kMaxFrameSize);
      case proto::MsgType::kArm: return proto::encode(proto::Arm{}, seq, out, proto::kMaxFrameSize);
      case proto::MsgType::kDisarm: return proto::encode(proto::Disarm{}, seq, out, proto::kMaxFrameSize);
      case proto::MsgType::kEstop: return proto::encode(proto::Estop{}, seq, out, proto::kMaxFrameSize);
      case proto::MsgType::kReset: return proto::encode(proto::Reset{}, seq, out, proto::kMaxFrameSize);
      case proto::MsgType::kConfigGet: return proto::encode(proto::ConfigGet{}, seq, out, proto::kMaxFrameSize);
      default: return 0;
    }
  };
  return enqueue(type, encode_empty, false, lock);
}

CommandResult Session::wait(std::future<CommandResult> f, proto::MsgType type) {
  // The I/O thread always completes the future (after max_tries at the latest); this bound is
  // the guarantee that a caller is never stuck even if that thread were wedged.
  if (f.wait_for(opt_.command_timeout) != std::future_status::ready) {
    CommandResult r;
    r.status = CommandResult::Status::kTimeout;
    r.type = type;
    r.message = type_name(type) + ": no outcome within " + std::to_string(opt_.command_timeout.count()) + " ms";
    return r;
  }
  return f.get();
}

CommandResult Session::set_targets(const proto::SetTargets& t) { return wait(submit_targets(t), proto::MsgType::kSetTargets); }
CommandResult Session::heartbeat() { return wait(submit(proto::MsgType::kHeartbeat), proto::MsgType::kHeartbeat); }
CommandResult Session::disarm() { return wait(submit(proto::MsgType::kDisarm), proto::MsgType::kDisarm); }
CommandResult Session::estop() { return wait(submit(proto::MsgType::kEstop), proto::MsgType::kEstop); }
CommandResult Session::reset() { return wait(submit(proto::MsgType::kReset), proto::MsgType::kReset); }

CommandResult Session::arm() {
  std::uint64_t gen = 0, disarms = 0;
  {
    std::lock_guard lock(mu_);
    gen = generation_;
    disarms = disarm_epoch_;
  }
  CommandResult r = wait(submit(proto::MsgType::kArm), proto::MsgType::kArm);
  if (r.ok()) {
    std::lock_guard lock(mu_);
    // An ACK from an older connection does not arm the new one, and a DISARM/ESTOP/RESET
    // submitted meanwhile (it went out after this ARM) wins even if the ACK was first.
    if (generation_ == gen && disarm_epoch_ == disarms && state_ == LinkState::kConnected) armed_ = true;
  }
  return r;
}

proto::DeviceConfig Session::get_config() {
  CommandResult r = wait(submit(proto::MsgType::kConfigGet), proto::MsgType::kConfigGet);
  if (!r.config) throw LinkError("CONFIG_GET failed: " + r.message);
  return *r.config;
}

CommandResult Session::set_config(const proto::DeviceConfig& config) {
  const proto::ConfigCheck check = proto::check_config(config);
  if (!check.ok) {
    CommandResult r;
    r.status = CommandResult::Status::kRefused;
    r.type = proto::MsgType::kConfigSet;
    r.message = "configuration refused locally: " +
                (check.servo == 0xFF ? std::string("watchdog_ms must be 20..10000, telemetry 0 or >= 10 ms, flags known")
                                     : "servo " + std::to_string(check.servo) +
                                           " needs 400 <= min <= home <= max <= 2600 and max_speed > 0");
    return r;
  }
  std::future<CommandResult> f;
  {
    std::unique_lock lock(mu_);
    proto::ConfigSet m{config};
    f = enqueue(proto::MsgType::kConfigSet,
                [&](std::uint8_t seq, std::uint8_t* out) { return proto::encode(m, seq, out, proto::kMaxFrameSize); },
                false, lock);
  }
  return wait(std::move(f), proto::MsgType::kConfigSet);
}

std::optional<TelemetrySnapshot> Session::telemetry() const {
  std::lock_guard lock(mu_);
  return telemetry_;
}

bool Session::wait_telemetry(const std::function<bool(const proto::Telemetry&)>& pred,
                             std::chrono::milliseconds timeout, TelemetrySnapshot* last, Clock::time_point after) {
  std::unique_lock lock(mu_);
  const bool ok = cv_.wait_for(lock, timeout, [&] {
    return telemetry_ && telemetry_->received > after && pred(telemetry_->telemetry);
  });
  if (last && telemetry_) *last = *telemetry_;
  return ok;
}

LinkState Session::state() const { return state_.load(); }
std::string Session::last_error() const {
  std::lock_guard lock(mu_);
  return last_error_;
}
std::optional<DeviceInfo> Session::device() const {
  std::lock_guard lock(mu_);
  return device_;
}
std::uint64_t Session::generation() const {
  std::lock_guard lock(mu_);
  return generation_;
}
bool Session::armed() const {
  std::lock_guard lock(mu_);
  return armed_;
}

LinkStats Session::stats() const {
  std::lock_guard lock(mu_);
  LinkStats s = stats_;
  const auto& ps = parser_.stats();
  s.host_crc_errors = ps.crc_errors;
  s.host_framing_errors = ps.length_errors + ps.truncated + ps.junk_runs;
  if (!rtt_ring_.empty()) {
    std::vector<double> sorted = rtt_ring_;
    std::sort(sorted.begin(), sorted.end());
    auto pct = [&](double p) {
      const auto i = static_cast<std::size_t>(p * static_cast<double>(sorted.size() - 1) + 0.5);
      return sorted[std::min(i, sorted.size() - 1)];
    };
    s.rtt.p50_ms = pct(0.50);
    s.rtt.p99_ms = pct(0.99);
  }
  if (telemetry_) {
    const auto& t = telemetry_->telemetry;
    s.have_device = true;
    s.device_good_frames = t.good_frames;
    s.device_crc_errors = t.crc_errors;
    s.device_framing_errors = t.framing_errors;
    s.device_overruns = t.overruns;
    s.device_uptime_ms = t.uptime_ms;
    s.device_loop_time_max_us = t.loop_time_max_us;
    s.device_rx_age_ms = t.rx_age_ms;
  }
  return s;
}

void Session::drop_connection(const std::string& why) {
  {
    std::lock_guard lock(mu_);
    drop_requested_ = true;
    drop_reason_ = why;
  }
  cv_.notify_all();
}

// ---- sending ----------------------------------------------------------------------------------

std::future<CommandResult> Session::enqueue(proto::MsgType type, const Encoder& encode, bool internal,
                                            std::unique_lock<std::mutex>& lock) {
  CommandResult refused;
  refused.type = type;
  refused.status = CommandResult::Status::kRefused;
  const bool handshake = type == proto::MsgType::kIdentify;
  const bool estop = type == proto::MsgType::kEstop;
  // Commands an ESTOP submitted after them voids (see supersede_before_estop).
  const bool voided_by_estop =
      type == proto::MsgType::kArm || type == proto::MsgType::kReset || type == proto::MsgType::kSetTargets;
  const std::uint64_t estops_at_submit = estop_epoch_;
  if (type == proto::MsgType::kDisarm || estop || type == proto::MsgType::kReset) {
    // From the moment it is submitted (before any wait), whatever the reply: this session no
    // longer claims the device is armed, and an ARM acknowledged meanwhile does not re-arm it.
    armed_ = false;
    ++disarm_epoch_;
  }
  if (estop) {
    ++estop_epoch_;
    cv_.notify_all();  // requests it voids that wait for a slot give up now, not at their deadline
  }
  if (!internal) {
    if (state_ == LinkState::kIncompatible) {
      refused.message = type_name(type) + " refused: " + last_error_;
      return ready(refused);
    }
    // A target for a link that is down is stale: the reconnected device is disarmed and would
    // refuse it, and waiting here would hold the caller (the backend's sender) for command_timeout.
    if (type == proto::MsgType::kSetTargets && state_ != LinkState::kConnected) {
      refused.status = CommandResult::Status::kLinkDown;
      refused.message = "SET_TARGETS: link " + to_string(state_) +
                        (last_error_.empty() ? std::string() : " (" + last_error_ + ")");
      return ready(refused);
    }
    // Bounded wait for the link and for a window slot: a caller never queues without limit. An
    // ESTOP takes no slot: a silent device with retransmitting requests must not hold it back.
    const auto deadline = Clock::now() + opt_.command_timeout;
    auto has_room = [&] { return estop || in_flight_.size() < opt_.max_in_flight; };
    cv_.wait_until(lock, deadline, [&] {
      return stop_ || state_ == LinkState::kIncompatible || (voided_by_estop && estop_epoch_ != estops_at_submit) ||
             (state_ == LinkState::kConnected && has_room());
    });
    if (voided_by_estop && estop_epoch_ != estops_at_submit) {
      refused.message = type_name(type) + " superseded by an ESTOP submitted while it waited; not sent";
      return ready(refused);
    }
    if (state_ != LinkState::kConnected || !has_room()) {
      refused.status = state_ == LinkState::kConnected ? CommandResult::Status::kTimeout : CommandResult::Status::kLinkDown;
      refused.message = type_name(type) + ": link " + to_string(state_) +
                        (state_ == LinkState::kConnected ? std::string(", send window full") : std::string()) +
                        (last_error_.empty() ? std::string() : " (" + last_error_ + ")");
      return ready(refused);
    }
  } else if (!transport_ || (!handshake && state_ != LinkState::kConnected && state_ != LinkState::kConnecting)) {
    refused.status = CommandResult::Status::kLinkDown;
    refused.message = "link down";
    return ready(refused);
  }
  // Only ESTOP and internal requests (heartbeat, handshake, post-reconnect DISARM, each bounded by
  // max_tries) go past max_in_flight, so this bound is never reached in practice; it keeps the SEQ
  // search below finite.
  if (in_flight_.size() >= 255) {
    refused.status = CommandResult::Status::kTimeout;
    refused.message = type_name(type) + ": 255 requests unacknowledged, no free sequence number";
    return ready(refused);
  }
  // Under mu_ from here to the write: the I/O thread cannot retransmit a voided request first.
  if (estop) supersede_before_estop();

  // Never reuse a SEQ that is still waiting for its reply.
  while (in_flight_.count(next_seq_)) ++next_seq_;
  const std::uint8_t seq = next_seq_++;
  std::uint8_t buf[proto::kMaxFrameSize];
  const std::size_t n = encode(seq, buf);
  if (n == 0) {
    refused.message = type_name(type) + ": cannot be encoded";
    return ready(refused);
  }
  Request req;
  req.type = type;
  req.seq = seq;
  req.frame.assign(buf, buf + n);
  req.internal = internal;
  req.tries = 1;
  req.first_sent = req.sent = Clock::now();
  auto fut = req.promise.get_future();
  const std::vector<std::uint8_t> bytes = req.frame;
  in_flight_.emplace(seq, std::move(req));
  if (type == proto::MsgType::kHeartbeat) ++stats_.heartbeats;
  write_locked(bytes, lock);
  return fut;
}

void Session::supersede_before_estop() {
  // Their first transmission went out before this ESTOP (the byte stream keeps the order), so the
  // device sees them first; a retransmission would come after it — a RESET would clear the latch,
  // an ARM or a target would follow a lost ESTOP frame. Complete them now instead.
  std::vector<std::uint8_t> seqs;
  for (const auto& [seq, req] : in_flight_)
    if (req.type == proto::MsgType::kArm || req.type == proto::MsgType::kReset || req.type == proto::MsgType::kSetTargets)
      seqs.push_back(seq);
  for (auto seq : seqs) {
    CommandResult r;
    r.status = CommandResult::Status::kRefused;
    r.message = type_name(in_flight_.at(seq).type) + " superseded by ESTOP (not retransmitted after it)";
    complete(seq, r);
  }
}

bool Session::write_locked(const std::vector<std::uint8_t>& bytes, std::unique_lock<std::mutex>& lock) {
  if (!transport_) return false;
  try {
    transport_->write(bytes);
    ++stats_.frames_sent;
    last_tx_ = Clock::now();
    return true;
  } catch (const TransportError& e) {
    lose_link(e.what(), lock);
    return false;
  }
}

void Session::complete(std::uint8_t seq, CommandResult r) {
  auto it = in_flight_.find(seq);
  if (it == in_flight_.end()) return;
  Request& req = it->second;
  r.type = req.type;
  r.seq = seq;
  r.tries = req.tries;
  r.rtt_ms = ms_between(req.sent, Clock::now());
  if (r.status == CommandResult::Status::kAck || r.status == CommandResult::Status::kNack) {
    if (req.tries == 1) record_rtt(r.rtt_ms);
  }
  if (r.message.empty()) {
    switch (r.status) {
      case CommandResult::Status::kAck: r.message = type_name(req.type) + " acknowledged"; break;
      case CommandResult::Status::kNack:
        r.message = type_name(req.type) + " refused by the device: " + to_string(r.nack_reason) +
                    (r.nack_reason == proto::NackReason::kState
                         ? " (device is " + to_string(static_cast<proto::DeviceState>(r.nack_detail)) + ")"
                         : std::string());
        break;
      default: break;
    }
  }
  req.promise.set_value(std::move(r));
  in_flight_.erase(it);
  cv_.notify_all();
}

void Session::record_rtt(double ms) {
  ++stats_.rtt.samples;
  if (stats_.rtt.samples == 1) {
    stats_.rtt.min_ms = stats_.rtt.max_ms = ms;
    srtt_ms_ = ms;
    rttvar_ms_ = ms / 2;
  } else {
    stats_.rtt.min_ms = std::min(stats_.rtt.min_ms, ms);
    stats_.rtt.max_ms = std::max(stats_.rtt.max_ms, ms);
    // RFC 6298 smoothing; the retransmit timeout is srtt + 4 rttvar with a floor.
    rttvar_ms_ = 0.75 * rttvar_ms_ + 0.25 * std::abs(srtt_ms_ - ms);
    srtt_ms_ = 0.875 * srtt_ms_ + 0.125 * ms;
  }
  if (rtt_ring_.size() < kRttWindow) {
    rtt_ring_.push_back(ms);
  } else {
    rtt_ring_[rtt_next_] = ms;
    rtt_next_ = (rtt_next_ + 1) % kRttWindow;
  }
}

std::chrono::milliseconds Session::retransmit_timeout() const {
  if (stats_.rtt.samples == 0) return opt_.retransmit_initial;
  const auto rto = std::chrono::milliseconds(static_cast<long>(srtt_ms_ + 4 * rttvar_ms_ + 1));
  return std::max(rto, opt_.retransmit_floor);
}

// ---- I/O thread -------------------------------------------------------------------------------

void Session::io_loop() {
  std::unique_lock lock(mu_);
  auto backoff = opt_.reconnect_backoff_min;
  std::uint8_t buf[512];
  while (!stop_) {
    if (!transport_) {
      if (state_ == LinkState::kIncompatible) {
        cv_.wait_for(lock, std::chrono::milliseconds(100));
        continue;
      }
      std::unique_ptr<Transport> t;
      lock.unlock();
      std::string error;
      try {
        t = open_();
      } catch (const std::exception& e) {
        error = e.what();
      }
      lock.lock();
      if (!t) {
        last_error_ = error;
        cv_.wait_for(lock, backoff, [&] { return stop_; });
        backoff = std::min(backoff * 2, opt_.reconnect_backoff_max);
        continue;
      }
      backoff = opt_.reconnect_backoff_min;
      transport_ = std::move(t);
      parser_.reset();
      last_device_seq_.reset();
      last_rx_ = Clock::now();
      start_handshake(lock);
      continue;
    }
    if (drop_requested_) {
      drop_requested_ = false;
      lose_link(drop_reason_, lock);
      continue;
    }
    std::shared_ptr<Transport> t = transport_;
    lock.unlock();
    std::size_t n = 0;
    std::string error;
    try {
      n = t->read_some(buf, kIoPoll);
    } catch (const TransportError& e) {
      error = e.what();
    }
    lock.lock();
    if (!error.empty()) {
      if (transport_ == t) lose_link(error, lock);
      continue;
    }
    if (transport_ != t) continue;  // replaced meanwhile
    const auto now = Clock::now();
    if (n > 0) last_rx_ = now;
    for (std::size_t i = 0; i < n && transport_ == t; ++i) {
      if (parser_.feed(buf[i]) == proto::ParseStatus::kFrame) handle_frame(parser_.frame(), lock);
      while (parser_.pending() && transport_ == t)
        if (parser_.poll() == proto::ParseStatus::kFrame) handle_frame(parser_.frame(), lock);
    }
    if (transport_ == t) service_timers(Clock::now(), lock);
  }
  // Shutting down: nobody may wait on a future that will never complete.
  transport_.reset();
  state_ = LinkState::kClosed;
  std::vector<std::uint8_t> seqs;
  for (auto& [seq, req] : in_flight_) seqs.push_back(seq);
  for (auto seq : seqs) {
    CommandResult r;
    r.status = CommandResult::Status::kLinkDown;
    r.message = "session closed";
    complete(seq, r);
  }
  cv_.notify_all();
}

void Session::start_handshake(std::unique_lock<std::mutex>& lock) {
  state_ = LinkState::kConnecting;
  armed_ = false;
  auto fut = enqueue(proto::MsgType::kIdentify,
                     [](std::uint8_t seq, std::uint8_t* out) { return proto::encode(proto::Identify{}, seq, out, proto::kMaxFrameSize); },
                     true, lock);
  (void)fut;  // completed in handle_frame (reply) or service_timers (timeout -> reconnect)
  identify_seq_ = next_seq_ - 1;
}

void Session::handle_frame(const proto::Frame& f, std::unique_lock<std::mutex>& lock) {
  ++stats_.frames_received;
  if (last_device_seq_) {
    const auto gap = static_cast<std::uint8_t>(f.seq - *last_device_seq_ - 1);
    stats_.device_frames_missed += gap;
  }
  last_device_seq_ = f.seq;

  switch (static_cast<proto::MsgType>(f.type)) {
    case proto::MsgType::kAck: {
      proto::Ack a;
      if (proto::decode(f, a) != proto::DecodeStatus::kOk) return;
      auto it = in_flight_.find(a.acked_seq);
      if (it == in_flight_.end() || static_cast<std::uint8_t>(it->second.type) != a.acked_type) return;
      ++stats_.acks;
      CommandResult r;
      r.status = CommandResult::Status::kAck;
      r.ack_detail = a.detail;
      complete(a.acked_seq, r);
      return;
    }
    case proto::MsgType::kNack: {
      proto::Nack nk;
      if (proto::decode(f, nk) != proto::DecodeStatus::kOk) return;
      auto it = in_flight_.find(nk.acked_seq);
      if (it == in_flight_.end() || static_cast<std::uint8_t>(it->second.type) != nk.acked_type) return;
      ++stats_.nacks;
      CommandResult r;
      r.status = CommandResult::Status::kNack;
      r.nack_reason = nk.reason;
      r.nack_detail = nk.detail;
      complete(nk.acked_seq, r);
      return;
    }
    case proto::MsgType::kIdentifyReply: {
      proto::IdentifyReply m;
      if (proto::decode(f, m) != proto::DecodeStatus::kOk) return;
      if (!identify_seq_ || m.req_seq != *identify_seq_ || !in_flight_.count(m.req_seq)) return;
      DeviceInfo info;
      info.name.assign(m.name, strnlen(m.name, proto::kDeviceNameSize));
      info.protocol_version = m.protocol_version;
      info.fw_major = m.fw_major;
      info.fw_minor = m.fw_minor;
      info.fw_patch = m.fw_patch;
      info.servo_count = m.servo_count;
      for (std::size_t i = 0; i < proto::kServoCount; ++i) info.limits[i] = m.limits[i];
      CommandResult r;
      r.status = CommandResult::Status::kAck;
      complete(m.req_seq, r);
      identify_seq_.reset();
      device_ = info;
      if (m.protocol_version != proto::kProtocolVersion) {
        state_ = LinkState::kIncompatible;
        last_error_ = "protocol version mismatch: this station speaks protocol v" +
                      std::to_string(proto::kProtocolVersion) + ", device '" + info.name + "' (firmware " +
                      std::to_string(info.fw_major) + "." + std::to_string(info.fw_minor) + "." +
                      std::to_string(info.fw_patch) + ") speaks v" + std::to_string(m.protocol_version) +
                      "; flash matching firmware or use a matching station";
        cv_.notify_all();
        return;
      }
      ++generation_;
      ++stats_.connects;
      // Known state after every (re)connect: DISARM holds the pulses where they are. The device
      // may still be ARMED if we were gone for less than its watchdog; we never resume that.
      state_ = LinkState::kConnected;
      armed_ = false;
      last_error_.clear();
      auto fut = enqueue(proto::MsgType::kDisarm,
                         [](std::uint8_t seq, std::uint8_t* out) { return proto::encode(proto::Disarm{}, seq, out, proto::kMaxFrameSize); },
                         true, lock);
      (void)fut;
      cv_.notify_all();
      return;
    }
    case proto::MsgType::kConfigReply: {
      proto::ConfigReply m;
      if (proto::decode(f, m) != proto::DecodeStatus::kOk) return;
      auto it = in_flight_.find(m.req_seq);
      if (it == in_flight_.end() || it->second.type != proto::MsgType::kConfigGet) return;
      CommandResult r;
      r.status = CommandResult::Status::kAck;
      r.config = m.config;
      complete(m.req_seq, r);
      return;
    }
    case proto::MsgType::kTelemetry: {
      proto::Telemetry t;
      if (proto::decode(f, t) != proto::DecodeStatus::kOk) return;
      ++stats_.telemetry_frames;
      telemetry_ = TelemetrySnapshot{t, Clock::now(), generation_};
      if (t.state != proto::DeviceState::kArmed) armed_ = false;  // the device left ARMED (watchdog, estop)
      cv_.notify_all();
      return;
    }
    default:
      return;
  }
}

void Session::service_timers(Clock::time_point now, std::unique_lock<std::mutex>& lock) {
  const auto rto = retransmit_timeout();
  std::vector<std::uint8_t> expired, resend;
  for (auto& [seq, req] : in_flight_) {
    if (now - req.sent < rto) continue;
    (req.tries >= opt_.max_tries ? expired : resend).push_back(seq);
  }
  for (auto seq : resend) {
    Request& req = in_flight_.at(seq);
    ++req.tries;
    req.sent = now;
    ++stats_.retransmits;
    const std::vector<std::uint8_t> bytes = req.frame;
    if (!write_locked(bytes, lock)) return;  // link lost: everything failed already
  }
  bool identify_failed = false;
  for (auto seq : expired) {
    auto it = in_flight_.find(seq);
    if (it == in_flight_.end()) continue;
    ++stats_.timeouts;
    if (it->second.type == proto::MsgType::kIdentify) identify_failed = true;
    CommandResult r;
    r.status = CommandResult::Status::kTimeout;
    r.message = type_name(it->second.type) + ": no reply after " + std::to_string(it->second.tries) + " tries (" +
                std::to_string(static_cast<long>(ms_between(it->second.first_sent, now))) + " ms)";
    complete(seq, r);
  }
  if (identify_failed) {
    lose_link("no IDENTIFY reply from " + (transport_ ? transport_->describe() : std::string("device")), lock);
    return;
  }
  if (state_ == LinkState::kConnected || state_ == LinkState::kIncompatible) {
    if (now - last_rx_ > opt_.silence_timeout) {
      lose_link("device silent for " + std::to_string(opt_.silence_timeout.count()) + " ms", lock);
      return;
    }
  }
  // Keyed to the transmitter being idle, not to nothing being in flight: a request waiting for
  // its retransmission must not starve the device's watchdog.
  if (state_ == LinkState::kConnected && now - last_tx_ >= opt_.heartbeat_period) {
    auto fut = enqueue(proto::MsgType::kHeartbeat,
                       [](std::uint8_t seq, std::uint8_t* out) { return proto::encode(proto::Heartbeat{}, seq, out, proto::kMaxFrameSize); },
                       true, lock);
    (void)fut;
  }
}

void Session::lose_link(const std::string& why, std::unique_lock<std::mutex>&) {
  // Not close(): the I/O thread may be polling this descriptor right now; the last shared_ptr
  // (the I/O thread's copy, released when its read returns) closes it.
  transport_.reset();
  ++stats_.link_losses;
  ++disarm_epoch_;
  last_error_ = why;
  if (state_ != LinkState::kIncompatible) state_ = LinkState::kConnecting;
  armed_ = false;
  identify_seq_.reset();
  std::vector<std::uint8_t> seqs;
  for (auto& [seq, req] : in_flight_) seqs.push_back(seq);
  for (auto seq : seqs) {
    CommandResult r;
    r.status = CommandResult::Status::kLinkDown;
    r.message = "link lost: " + why;
    complete(seq, r);
  }
  cv_.notify_all();
}

}  // namespace telearm::link
