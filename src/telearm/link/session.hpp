// session.hpp — a protocol v1 session with one device over a Transport.
//
// What it does: IDENTIFY handshake with a protocol-version check; 8-bit sequence numbers; replies
// matched by acked_seq / req_seq; bounded retransmission (same bytes, same SEQ) with a timeout
// derived from the measured RTT and a floor; a HEARTBEAT whenever the link has been idle for
// heartbeat_period (well inside the firmware's 250 ms watchdog); TELEMETRY decoded into a
// latest-value snapshot; RTT and link-health statistics; automatic reconnection with backoff when
// the transport fails or the device falls silent.
//
// Safety: the session never arms by itself. After any reconnection it sends DISARM (the device
// holds its pulses) and reports armed() == false; only an explicit arm() moves the device again.
// ESTOP is never held back: it is written at once whatever the send window holds (it may exceed
// max_in_flight), and it supersedes every ARM, RESET and SET_TARGETS submitted before it — those
// in flight are completed as refused (never retransmitted after it), those still waiting for a
// window slot are refused at once — so nothing sent before an e-stop reaches the device
// after it. A hang-up, end of file or write error on the transport is a link loss at once; the
// silence timeout is only for a device that is there but mute.
//
// Threading: one internal I/O thread owns reading, parsing, retransmission, heartbeats and
// reconnection. The public API is thread-safe: commands are encoded and written from the
// caller's thread, then completed by the I/O thread (std::future). Every blocking call has a
// deadline and returns a CommandResult (or throws LinkError) with a message; none blocks forever.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "telearm/link/link_stats.hpp"
#include "telearm/link/protocol/protocol.hpp"
#include "telearm/link/transport.hpp"

namespace telearm::link {

namespace proto = telearm::protocol;
using Clock = std::chrono::steady_clock;

// Bad use or an unusable device (version mismatch, no answer): the message says what and why.
class LinkError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SessionOptions {
  int max_tries = 3;                                   // sends per request (1 + retransmits)
  std::chrono::milliseconds retransmit_floor{25};      // never retransmit sooner than this
  std::chrono::milliseconds retransmit_initial{100};   // before any RTT was measured
  std::chrono::milliseconds heartbeat_period{100};     // idle time before a HEARTBEAT (< 250 ms watchdog)
  std::chrono::milliseconds silence_timeout{1000};     // no byte this long = device gone (telemetry is 20 Hz)
  std::chrono::milliseconds command_timeout{2000};     // bound on every blocking call
  std::chrono::milliseconds reconnect_backoff_min{50};
  std::chrono::milliseconds reconnect_backoff_max{1000};
  std::size_t max_in_flight = 4;                       // unacknowledged requests at once
};

struct DeviceInfo {
  std::string name;
  std::uint8_t protocol_version = 0;
  std::uint8_t fw_major = 0, fw_minor = 0, fw_patch = 0;
  std::uint8_t servo_count = 0;
  std::array<proto::ServoLimits, proto::kServoCount> limits{};
};

struct CommandResult {
  enum class Status { kAck, kNack, kTimeout, kLinkDown, kRefused };
  Status status = Status::kTimeout;
  proto::MsgType type = proto::MsgType::kHeartbeat;
  std::uint8_t seq = 0;
  std::uint8_t ack_detail = 0;   // ACK detail (SET_TARGETS: clamped-servo mask)
  proto::NackReason nack_reason = proto::NackReason::kUnknownType;
  std::uint8_t nack_detail = 0;  // kState: device state; kRange: servo index
  int tries = 0;
  double rtt_ms = 0;             // of the try that was answered
  std::string message;           // human-readable outcome, for errors and logs
  std::optional<proto::DeviceConfig> config;  // CONFIG_GET's reply
  [[nodiscard]] bool ok() const { return status == Status::kAck; }
};

struct TelemetrySnapshot {
  proto::Telemetry telemetry;
  Clock::time_point received;
  std::uint64_t generation = 0;  // connection it came from (increments on every reconnect)
};

enum class LinkState { kConnecting, kConnected, kIncompatible, kClosed };

std::string to_string(proto::DeviceState s);
std::string to_string(proto::NackReason r);
std::string to_string(LinkState s);

class Session {
 public:
  // Starts the I/O thread, which opens the transport and handshakes in the background.
  explicit Session(TransportFactory open, SessionOptions options = {});
  ~Session();  // stops the I/O thread; does not disarm (call disarm() first if that matters)
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  // Waits for a completed handshake. Throws LinkError naming the transport and the reason
  // (cannot open, no IDENTIFY reply, protocol version mismatch with both versions).
  DeviceInfo wait_connected(std::chrono::milliseconds timeout);

  // Asynchronous commands: the future is always completed (ACK, NACK, timeout after max_tries,
  // link down, or refused locally), never abandoned. A command waits (bounded by command_timeout)
  // for a free window slot and for a link that is reconnecting; SET_TARGETS does not wait for a
  // reconnection (the reconnected device is disarmed and would refuse it) and ESTOP never waits
  // for a window slot.
  std::future<CommandResult> submit_targets(const proto::SetTargets& targets);
  std::future<CommandResult> submit(proto::MsgType type);  // HEARTBEAT, ARM, DISARM, ESTOP, RESET

  // Blocking forms, bounded by options.command_timeout.
  CommandResult set_targets(const proto::SetTargets& targets);
  CommandResult arm();
  CommandResult disarm();
  CommandResult estop();
  CommandResult reset();
  CommandResult heartbeat();
  proto::DeviceConfig get_config();           // throws LinkError on failure
  CommandResult set_config(const proto::DeviceConfig& config);

  // Latest TELEMETRY (empty before the first).
  [[nodiscard]] std::optional<TelemetrySnapshot> telemetry() const;
  // Waits until a TELEMETRY received after `after` satisfies pred; the last snapshot seen
  // (satisfying or not) is returned in `last`. False on timeout.
  bool wait_telemetry(const std::function<bool(const proto::Telemetry&)>& pred,
                      std::chrono::milliseconds timeout, TelemetrySnapshot* last = nullptr,
                      Clock::time_point after = Clock::time_point{});

  [[nodiscard]] LinkState state() const;           // lock-free (status paths may poll it)
  [[nodiscard]] std::string last_error() const;   // why the link is not connected, if it is not
  [[nodiscard]] std::optional<DeviceInfo> device() const;
  [[nodiscard]] std::uint64_t generation() const;  // 1 after the first handshake, +1 per reconnect
  [[nodiscard]] bool armed() const;                // this session armed the device and nothing since undid it
  [[nodiscard]] LinkStats stats() const;

  // Drops the current transport as if the device had vanished (tests, operator "reconnect").
  void drop_connection(const std::string& why);

 private:
  struct Request {
    proto::MsgType type;
    std::uint8_t seq = 0;
    std::vector<std::uint8_t> frame;
    int tries = 0;
    Clock::time_point sent;
    Clock::time_point first_sent;
    std::promise<CommandResult> promise;
    bool internal = false;  // handshake / heartbeat / post-reconnect disarm: no caller waits
  };

  // Encodes one frame with the given SEQ into out (capacity kMaxFrameSize); returns its length.
  using Encoder = std::function<std::size_t(std::uint8_t seq, std::uint8_t* out)>;

  // Both with mu_ held. enqueue waits (bounded) for a window slot, then writes the frame.
  std::future<CommandResult> enqueue(proto::MsgType type, const Encoder& encode, bool internal,
                                     std::unique_lock<std::mutex>& lock);
  bool write_locked(const std::vector<std::uint8_t>& bytes, std::unique_lock<std::mutex>& lock);
  void supersede_before_estop();  // mu_ held: completes in-flight ARM/RESET/SET_TARGETS as refused
  CommandResult wait(std::future<CommandResult> f, proto::MsgType type);

  void io_loop();
  void start_handshake(std::unique_lock<std::mutex>& lock);
  void handle_frame(const proto::Frame& f, std::unique_lock<std::mutex>& lock);
  void complete(std::uint8_t seq, CommandResult r);
  void service_timers(Clock::time_point now, std::unique_lock<std::mutex>& lock);
  void lose_link(const std::string& why, std::unique_lock<std::mutex>& lock);
  std::chrono::milliseconds retransmit_timeout() const;
  void record_rtt(double ms);

  const TransportFactory open_;
  const SessionOptions opt_;

  mutable std::mutex mu_;
  std::condition_variable cv_;            // state, telemetry, window changes
  std::shared_ptr<Transport> transport_;  // null while disconnected
  // Written under mu_; atomic so state() never waits for a caller that holds mu_ across a write.
  std::atomic<LinkState> state_{LinkState::kConnecting};
  std::string last_error_;
  bool stop_ = false;
  bool armed_ = false;
  bool drop_requested_ = false;
  std::string drop_reason_;
  std::uint8_t next_seq_ = 0;
  std::uint64_t generation_ = 0;
  std::uint64_t estop_epoch_ = 0;   // +1 per ESTOP submitted: ARM/RESET/SET_TARGETS older than it are void
  std::uint64_t disarm_epoch_ = 0;  // +1 per DISARM/ESTOP/RESET submitted and per link loss
  std::optional<DeviceInfo> device_;
  std::map<std::uint8_t, Request> in_flight_;
  std::optional<std::uint8_t> identify_seq_;
  std::optional<TelemetrySnapshot> telemetry_;
  Clock::time_point last_tx_;
  Clock::time_point last_rx_;
  std::optional<std::uint8_t> last_device_seq_;
  LinkStats stats_;
  std::vector<double> rtt_ring_;
  std::size_t rtt_next_ = 0;
  double srtt_ms_ = 0, rttvar_ms_ = 0;
  proto::FrameParser parser_;
  std::thread io_;
};

}  // namespace telearm::link
