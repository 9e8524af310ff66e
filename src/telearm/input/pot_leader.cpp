// pot_leader.cpp — the potentiometer leader: calibration, the device over protocol v1, and the
// simulated leader in telearm-avrsim (see the header).
#include "telearm/input/pot_leader.hpp"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "telearm/link/protocol/protocol_names.hpp"
#include "telearm/link/serial_transport.hpp"
#include "telearm/link/simulated_arm.hpp"

namespace telearm::input {
namespace {

namespace proto = telearm::protocol;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

constexpr const char* kLeaderName = "telearm-leader";

// ---- calibration JSON -------------------------------------------------------------------------

std::string type_name(const json& v) { return v.type_name(); }

double number_field(const json& obj, const char* key, const std::string& where) {
  if (!obj.contains(key)) throw std::invalid_argument(where + ": missing \"" + key + "\" (expected a number)");
  const json& v = obj.at(key);
  if (!v.is_number()) {
    throw std::invalid_argument(where + ".\"" + key + "\": expected a number, got " + type_name(v) + " " + v.dump());
  }
  return v.get<double>();
}

void only_keys(const json& obj, std::initializer_list<const char*> keys, const std::string& where) {
  for (const auto& item : obj.items()) {
    const std::string k = item.key();
    if (std::none_of(keys.begin(), keys.end(), [&](const char* known) { return k == known; })) {
      std::string list;
      for (const char* known : keys) list += std::string(list.empty() ? "" : ", ") + "\"" + known + "\"";
      throw std::invalid_argument(where + ": unknown key \"" + k + "\" (expected " + list + ")");
    }
  }
}

void check_counts(double c, const std::string& where) {
  if (!std::isfinite(c) || c < 0 || c > kPotMaxCounts) {
    std::ostringstream s;
    s << where << ": expected ADC counts 0..1023, got " << c;
    throw std::invalid_argument(s.str());
  }
}

}  // namespace

void PotLeaderCalibration::validate() const {
  if (joints.empty() || static_cast<int>(joints.size()) > kPotChannels || static_cast<int>(joints.size()) > kMaxDof) {
    throw std::invalid_argument("calibration: expected 1.." + std::to_string(kPotChannels) + " joints (one per pot, A0 up), got " +
                                std::to_string(joints.size()));
  }
  for (std::size_t i = 0; i < joints.size(); ++i) {
    const std::string where = "calibration: joints[" + std::to_string(i) + "]";
    check_counts(joints[i].zero_counts, where + ".zero_counts");
    const double r = joints[i].rad_per_count;
    // 1023 counts spanning more than a full turn or less than a milliradian is a typo.
    if (!std::isfinite(r) || std::abs(r) < 1e-6 || std::abs(r) > 2 * 3.14159265358979323846 / 1023.0 * 4) {
      std::ostringstream s;
      s << where << ".rad_per_count: expected a non-zero number of rad per count (sign = direction; e.g. 0.0046 "
        << "for a 270 degree pot), got " << r;
      throw std::invalid_argument(s.str());
    }
  }
  if (gripper) {
    if (gripper->channel < 0 || gripper->channel >= kPotChannels) {
      throw std::invalid_argument("calibration: gripper.channel: expected 0.." + std::to_string(kPotChannels - 1) + " (A0..A5), got " +
                                  std::to_string(gripper->channel));
    }
    if (gripper->channel < static_cast<int>(joints.size())) {
      throw std::invalid_argument("calibration: gripper.channel " + std::to_string(gripper->channel) + " is joint " +
                                  std::to_string(gripper->channel) + "'s pot (joint i reads channel i; expected a channel >= " +
                                  std::to_string(joints.size()) + ")");
    }
    check_counts(gripper->closed_counts, "calibration: gripper.closed_counts");
    check_counts(gripper->open_counts, "calibration: gripper.open_counts");
    if (gripper->closed_counts == gripper->open_counts) {
      throw std::invalid_argument("calibration: gripper: expected closed_counts != open_counts, both are " +
                                  std::to_string(gripper->open_counts));
    }
  }
}

JointSample PotLeaderCalibration::to_sample(std::span<const std::uint16_t> counts, std::uint32_t device_seq) const {
  JointSample s;
  s.count = static_cast<int>(joints.size());
  for (std::size_t i = 0; i < joints.size() && i < counts.size(); ++i)
    s.q[i] = (counts[i] - joints[i].zero_counts) * joints[i].rad_per_count;
  if (gripper && static_cast<std::size_t>(gripper->channel) < counts.size()) {
    const double g = (counts[static_cast<std::size_t>(gripper->channel)] - gripper->closed_counts) /
                     (gripper->open_counts - gripper->closed_counts);
    s.has_gripper = true;
    s.gripper_open = std::clamp(g, 0.0, 1.0);
  }
  s.device_seq = device_seq;
  return s;
}

std::array<double, kPotChannels> PotLeaderCalibration::counts_for(std::span<const double> q_rad,
                                                                  std::optional<double> gripper_open) const {
  if (q_rad.size() != joints.size()) {
    throw std::invalid_argument("expected " + std::to_string(joints.size()) + " joint angles, got " + std::to_string(q_rad.size()));
  }
  std::array<double, kPotChannels> c{};
  c.fill(kPotMaxCounts / 2);
  for (std::size_t i = 0; i < joints.size(); ++i) {
    c[i] = joints[i].zero_counts + q_rad[i] / joints[i].rad_per_count;
    if (!(c[i] >= -0.5 && c[i] <= kPotMaxCounts + 0.5)) {
      std::ostringstream s;
      s << "joint " << i << " at " << q_rad[i] << " rad needs " << c[i] << " counts, beyond the pot's 0..1023";
      throw std::out_of_range(s.str());
    }
  }
  if (gripper) {
    const double g = std::clamp(gripper_open.value_or(0.0), 0.0, 1.0);
    c[static_cast<std::size_t>(gripper->channel)] = gripper->closed_counts + g * (gripper->open_counts - gripper->closed_counts);
  }
  return c;
}

PotLeaderCalibration default_pot_leader_calibration() {
  PotLeaderCalibration c;
  c.joints.assign(5, PotJointCalibration{});
  c.gripper = PotGripperCalibration{};
  return c;
}

PotLeaderCalibration parse_pot_leader_calibration(std::string_view json_text, std::string_view source) {
  const std::string src(source);
  json doc;
  try {
    doc = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw std::invalid_argument(src + ": not JSON (" + e.what() + ")");
  }
  if (!doc.is_object()) throw std::invalid_argument(src + ": expected a JSON object {\"joints\":[...]}, got " + type_name(doc));
  only_keys(doc, {"joints", "gripper"}, src);
  if (!doc.contains("joints") || !doc["joints"].is_array()) {
    throw std::invalid_argument(src + ": expected \"joints\": an array of {\"zero_counts\":..,\"rad_per_count\":..}, got " +
                                (doc.contains("joints") ? type_name(doc["joints"]) : std::string("nothing")));
  }
  PotLeaderCalibration c;
  const json& joints = doc["joints"];
  for (std::size_t i = 0; i < joints.size(); ++i) {
    const std::string where = src + ": joints[" + std::to_string(i) + "]";
    const json& j = joints[i];
    if (!j.is_object()) throw std::invalid_argument(where + ": expected an object, got " + type_name(j));
    only_keys(j, {"zero_counts", "rad_per_count"}, where);
    c.joints.push_back({number_field(j, "zero_counts", where), number_field(j, "rad_per_count", where)});
  }
  if (doc.contains("gripper") && !doc["gripper"].is_null()) {
    const json& g = doc["gripper"];
    const std::string where = src + ": gripper";
    if (!g.is_object()) throw std::invalid_argument(where + ": expected an object or null, got " + type_name(g));
    only_keys(g, {"channel", "closed_counts", "open_counts"}, where);
    if (!g.contains("channel") || !g["channel"].is_number_integer()) {
      throw std::invalid_argument(where + ".\"channel\": expected an integer 0..5, got " +
                                  (g.contains("channel") ? g["channel"].dump() : std::string("nothing")));
    }
    c.gripper = PotGripperCalibration{g["channel"].get<int>(), number_field(g, "closed_counts", where),
                                      number_field(g, "open_counts", where)};
  }
  try {
    c.validate();
  } catch (const std::invalid_argument& e) {
    std::string what = e.what();
    const std::string prefix = "calibration: ";
    if (what.rfind(prefix, 0) == 0) what = what.substr(prefix.size());
    throw std::invalid_argument(src + ": " + what);
  }
  return c;
}

PotLeaderCalibration load_pot_leader_calibration(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("leader calibration '" + path + "': cannot open: " + std::strerror(errno));
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_pot_leader_calibration(ss.str(), "leader calibration '" + path + "'");
}

// ---- PotLeader --------------------------------------------------------------------------------

PotLeader::PotLeader(link::TransportFactory open, std::string where, PotLeaderCalibration calibration,
                     PotLeaderOptions options)
    : open_(std::move(open)), where_(std::move(where)), calibration_(std::move(calibration)), options_(options) {
  calibration_.validate();
}

PotLeader::~PotLeader() { stop(); }

std::string PotLeader::describe() const {
  std::string id;
  {
    std::lock_guard lock(mu_);
    id = identity_;
  }
  return "potentiometer leader on " + where_ + (id.empty() ? std::string() : " (" + id + ")");
}

namespace {

std::string device_name(const proto::IdentifyReply& r) {
  std::string name(r.name, strnlen(r.name, sizeof r.name));
  return name;
}

void write_msg(link::Transport& t, const auto& msg, std::uint8_t seq) {
  std::uint8_t buf[proto::kMaxFrameSize];
  const std::size_t n = proto::encode(msg, seq, buf, sizeof buf);
  t.write(std::span<const std::uint8_t>(buf, n));
}

}  // namespace

void PotLeader::start(Sink& sink) {
  if (reader_.joinable()) throw std::runtime_error(describe() + ": already started");
  stop_ = false;
  connect();  // on the caller's thread, so start() fails with the reason when it is the wrong device
  sink_ = &sink;
  reader_ = std::thread([this] { run(); });
}

void PotLeader::connect() {
  std::unique_ptr<link::Transport> t;
  try {
    t = open_();
  } catch (const std::exception& e) {
    throw std::runtime_error("potentiometer leader on " + where_ + ": cannot open: " + e.what());
  }
  parser_.reset();
  // The handshake. LEADER_SAMPLE frames may already arrive (the IDENTIFY starts the stream): skipped.
  const auto deadline = Clock::now() + options_.handshake_timeout;
  auto next_identify = Clock::now();
  std::uint8_t identify_seq = 0;
  std::optional<proto::IdentifyReply> reply;
  std::uint8_t buf[256];
  try {
    while (!reply && Clock::now() < deadline && !stop_) {
      if (Clock::now() >= next_identify) {
        identify_seq = tx_seq_++;
        write_msg(*t, proto::Identify{}, identify_seq);
        next_identify = Clock::now() + options_.identify_retry;
      }
      const std::size_t n = t->read_some(buf, std::chrono::milliseconds(20));
      // The whole chunk goes through the parser, also after the reply: the frame that follows
      // it must stay whole for the reader thread.
      for (std::size_t i = 0; i < n; ++i) {
        auto status = parser_.feed(buf[i]);
        for (;;) {
          proto::IdentifyReply r;
          if (!reply && status == proto::ParseStatus::kFrame &&
              proto::decode(parser_.frame(), r) == proto::DecodeStatus::kOk && r.req_seq == identify_seq) {
            reply = r;
          }
          if (!parser_.pending()) break;
          status = parser_.poll();
        }
      }
    }
  } catch (const link::TransportError& e) {
    t->close();
    throw std::runtime_error("potentiometer leader on " + where_ + ": link lost during the handshake: " + e.what());
  }
  if (!reply) {
    t->close();
    if (stop_) throw std::runtime_error("potentiometer leader on " + where_ + ": stopped during the handshake");
    throw std::runtime_error("potentiometer leader on " + where_ + ": no IDENTIFY_REPLY within " +
                             std::to_string(options_.handshake_timeout.count()) +
                             " ms (expected a board running the telearm leader firmware, telearm_fw_leader, at " +
                             std::to_string(options_.baud) + " baud)");
  }
  const std::string name = device_name(*reply);
  const std::string version = std::to_string(reply->fw_major) + "." + std::to_string(reply->fw_minor) + "." +
                              std::to_string(reply->fw_patch);
  if (name != kLeaderName) {
    t->close();
    throw std::runtime_error("potentiometer leader on " + where_ + ": the device there is '" + name + "' " + version +
                             ", not a leader (expected IDENTIFY name '" + kLeaderName +
                             "': flash firmware/telearm_fw_leader.hex; 'telearm-fw' is the follower arm controller)");
  }
  if (reply->protocol_version != proto::kProtocolVersion) {
    t->close();
    throw std::runtime_error("potentiometer leader on " + where_ + ": speaks protocol v" +
                             std::to_string(reply->protocol_version) + ", expected v" + std::to_string(proto::kProtocolVersion));
  }
  const auto& st = parser_.stats();
  parser_errors_reported_ = st.crc_errors + st.length_errors + st.truncated + st.junk_runs;
  std::lock_guard lock(mu_);
  if (transport_) transport_->close();
  transport_ = std::move(t);
  identity_ = name + " " + version;
  stats_.connected = true;
  last_sample_time_ = Clock::now();
  last_seq_.reset();  // a board plugged in again starts its counter anew
  silent_reported_ = false;
}

bool PotLeader::reconnect(const std::string& why) {
  if (!options_.reopen) {
    report("link lost (" + why + "); " + (options_.reopen_reason.empty() ? std::string("not reopened") : options_.reopen_reason) +
           ": no more samples until the leader is started again");
    return false;
  }
  report("link lost (" + why + "); reopening every " + std::to_string(options_.reopen_interval.count()) +
         " ms (the follower holds until the operator engages again)");
  std::string last_failure;
  while (!stop_) {
    // The wait is the sleep, in slices so stop() never waits long.
    const auto until = Clock::now() + options_.reopen_interval;
    while (!stop_ && Clock::now() < until) std::this_thread::sleep_for(std::min<Clock::duration>(std::chrono::milliseconds(20), until - Clock::now()));
    if (stop_) break;
    try {
      connect();
      return true;
    } catch (const std::exception& e) {
      // A missing port is the expected state while unplugged; anything else (another device
      // on the port, no answer) is said once per kind.
      const std::string what = e.what();
      if (what != last_failure && what.find("cannot open") == std::string::npos) report("reopening: " + what);
      last_failure = what;
    }
  }
  return false;
}

void PotLeader::stop() noexcept {
  stop_ = true;
  if (reader_.joinable()) reader_.join();
  if (transport_) {
    try {
      transport_->close();
    } catch (...) {
    }
  }
  std::lock_guard lock(mu_);
  stats_.connected = false;
}

DeviceStats PotLeader::stats() const {
  std::lock_guard lock(mu_);
  return stats_;
}

std::uint64_t PotLeader::lost_samples() const {
  std::lock_guard lock(mu_);
  return lost_;
}

void PotLeader::report(const std::string& what) {
  const std::string text = describe() + ": " + what;
  {
    std::lock_guard lock(mu_);
    ++stats_.errors;
    stats_.last_error = text;
  }
  sink_->device_error(text);
}

void PotLeader::handle_frame(const proto::Frame& f) {
  if (f.type != static_cast<std::uint8_t>(proto::MsgType::kLeaderSample)) return;  // ACK, TELEMETRY: not needed
  proto::LeaderSample m;
  const auto status = proto::decode(f, m);
  if (status != proto::DecodeStatus::kOk) {
    report(std::string("LEADER_SAMPLE did not decode (") + proto::decode_status_name(status) + ", " +
           std::to_string(f.length) + " payload bytes; expected " + std::to_string(proto::kLeaderSampleWireSize) +
           " bytes, counts 0..1023); skipped");
    return;
  }
  const JointSample s = calibration_.to_sample(m.counts, m.sample_seq);
  {
    std::lock_guard lock(mu_);
    if (last_seq_) {
      const auto ahead = static_cast<std::uint16_t>(m.sample_seq - *last_seq_);
      if (ahead == 0) return;  // the same sample again (a line that repeats bytes): delivered once
      // Far "behind" is a device that restarted its counter (a reset), not 65000 lost samples.
      if (ahead < 0x8000u) lost_ += ahead - 1u;
    }
    last_seq_ = m.sample_seq;
    ++stats_.samples;
    stats_.connected = true;
    last_sample_time_ = Clock::now();
  }
  silent_reported_ = false;
  sink_->joints(s);
}

// Corrupt frames and junk are counted by the parser; each batch of new ones is one report.
void PotLeader::account_parser() {
  const auto& st = parser_.stats();
  const std::uint64_t total = std::uint64_t{st.crc_errors} + st.length_errors + st.truncated + st.junk_runs;
  if (total == parser_errors_reported_) return;
  const std::uint64_t added = total - parser_errors_reported_;
  parser_errors_reported_ = total;
  report(std::to_string(added) + " corrupt frame(s) or junk run(s) skipped (so far: " + std::to_string(st.crc_errors) +
         " CRC errors, " + std::to_string(st.length_errors) + " bad lengths, " + std::to_string(st.truncated) +
         " truncated, " + std::to_string(st.junk_runs) + " junk runs); samples continue");
}

void PotLeader::run() {
  auto next_heartbeat = Clock::now();
  std::uint8_t buf[512];
  while (!stop_) {
    try {
      const auto now = Clock::now();
      if (now >= next_heartbeat) {
        write_msg(*transport_, proto::Heartbeat{}, tx_seq_++);
        next_heartbeat = now + options_.heartbeat_period;
      }
      const std::size_t n = transport_->read_some(buf, std::chrono::milliseconds(20));
      if (n == 0 && !parser_.idle()) {
        // A partial frame and then silence: give it up, so its bytes are rescanned.
        auto status = parser_.abandon();
        for (;;) {
          if (status == proto::ParseStatus::kFrame) handle_frame(parser_.frame());
          if (!parser_.pending()) break;
          status = parser_.poll();
        }
      }
      for (std::size_t i = 0; i < n; ++i) {
        auto status = parser_.feed(buf[i]);
        for (;;) {
          if (status == proto::ParseStatus::kFrame) handle_frame(parser_.frame());
          if (!parser_.pending()) break;
          status = parser_.poll();
        }
      }
      account_parser();
      bool silent = false;
      {
        std::lock_guard lock(mu_);
        silent = Clock::now() - last_sample_time_ > options_.silence_timeout;
        if (silent) stats_.connected = false;
      }
      if (silent && !silent_reported_) {
        silent_reported_ = true;
        report("no LEADER_SAMPLE for " + std::to_string(options_.silence_timeout.count()) +
               " ms (expected one every " + std::to_string(proto::kLeaderSamplePeriodMs) + " ms); still listening");
      }
    } catch (const link::TransportError& e) {
      {
        std::lock_guard lock(mu_);
        stats_.connected = false;
      }
      if (!reconnect(e.what())) return;
      next_heartbeat = Clock::now();
    }
  }
}

std::unique_ptr<InputDevice> make_pot_leader(const std::string& path, PotLeaderCalibration calibration) {
  PotLeaderOptions o;
  // A pseudo-terminal's number goes to the next program that opens one: a lost pty is never
  // reopened. A USB serial adapter's path comes back when the board is plugged in again.
  if (path.rfind("/dev/pts/", 0) == 0) {
    o.reopen = false;
    o.reopen_reason = "a pty is not reopened (its number goes to the next program that opens one)";
  }
  return std::make_unique<PotLeader>(link::serial_factory(path, o.baud), path, std::move(calibration), o);
}

// ---- PotLeaderSim -----------------------------------------------------------------------------

std::string find_leader_firmware_elf(const std::string& self_exe) {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("TELEARM_LEADER_FIRMWARE_ELF"); env && *env) return env;
  const fs::path dir = fs::path(self_exe).parent_path();
  for (const fs::path& p : {dir / "telearm_fw_leader.elf", dir / ".." / ".." / "firmware" / "telearm_fw_leader.elf",
                            fs::path(TELEARM_LEADER_FIRMWARE_ELF_DEFAULT)}) {
    std::error_code ec;
    if (fs::is_regular_file(p, ec)) return fs::weakly_canonical(p, ec).string();
  }
  return {};
}

int PotLeaderSim::millivolts_for_counts(int counts) {
  const int c = std::clamp(counts, 0, static_cast<int>(kPotMaxCounts));
  // The middle of the count's voltage interval [c, c+1) * 5000 / 1023, so rounding to whole
  // millivolts (4.9 mV a count) cannot cross into a neighbour.
  const double mv = (c + 0.5) * 5000.0 / 1023.0;
  return std::clamp(static_cast<int>(std::lround(mv)), 0, 5000);
}

PotLeaderSim::PotLeaderSim(PotLeaderCalibration calibration, PotLeaderSimOptions options)
    : calibration_(std::move(calibration)), options_(std::move(options)) {
  calibration_.validate();
  std::string exe = options_.avrsim_exe.empty() ? link::find_avrsim_exe(options_.self_exe) : options_.avrsim_exe;
  std::string elf = options_.leader_elf.empty() ? find_leader_firmware_elf(options_.self_exe) : options_.leader_elf;
  if (exe.empty()) throw std::runtime_error("simulated leader: telearm-avrsim not found (build it, or set TELEARM_AVRSIM)");
  if (elf.empty()) {
    throw std::runtime_error("simulated leader: the leader firmware telearm_fw_leader.elf was not found (build target "
                             "telearm_fw_leader, or set TELEARM_LEADER_FIRMWARE_ELF)");
  }
  char tmpl[] = "/tmp/telearm-leader-XXXXXX";
  if (!mkdtemp(tmpl)) throw std::runtime_error(std::string("simulated leader: mkdtemp: ") + std::strerror(errno));
  dir_ = tmpl;
  adc_link_ = dir_ + "/adc";
  link::SimulatedArmOptions o;
  o.avrsim_exe = exe;
  o.firmware_elf = elf;
  o.speed = options_.speed;
  o.report_hz = 0;
  o.log_path = options_.log_path;
  o.extra_args = {"--adc-pty", adc_link_};
  // Every pot starts at mid travel (the calibration's channels without a role stay there).
  for (int ch = 0; ch < kPotChannels; ++ch) {
    o.extra_args.push_back("--adc");
    o.extra_args.push_back(std::to_string(ch) + "=" + std::to_string(millivolts_for_counts(511)));
  }
  o.extra_args.insert(o.extra_args.end(), options_.extra_args.begin(), options_.extra_args.end());
  try {
    sim_ = std::make_shared<link::SimulatedArm>(o);
  } catch (...) {
    std::filesystem::remove_all(dir_);
    throw;
  }
  // The ready line comes after the link exists.
  adc_fd_ = ::open(adc_link_.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC | O_NONBLOCK);
  if (adc_fd_ < 0) {
    const std::string why = std::strerror(errno);
    sim_.reset();
    std::filesystem::remove_all(dir_);
    throw std::runtime_error("simulated leader: cannot open its --adc-pty " + adc_link_ + ": " + why);
  }
}

PotLeaderSim::~PotLeaderSim() {
  if (adc_fd_ >= 0) ::close(adc_fd_);
  sim_.reset();  // the simulator removes its link at exit
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

const std::string& PotLeaderSim::pty() const { return sim_->pty(); }
pid_t PotLeaderSim::pid() const { return sim_->pid(); }

link::TransportFactory PotLeaderSim::transport_factory() const {
  PotLeaderOptions o;
  return link::simulated_arm_factory(sim_, o.baud);
}

std::unique_ptr<PotLeader> PotLeaderSim::make_device(PotLeaderOptions options) const {
  // Nothing restarts a simulator that is gone: its pty is not reopened.
  options.reopen = false;
  options.reopen_reason = "a simulated leader is not restarted";
  return std::make_unique<PotLeader>(link::simulated_arm_factory(sim_, options.baud), sim_->pty(), calibration_, options);
}

void PotLeaderSim::command(const std::string& line) {
  const std::string text = line + "\n";
  if (::write(adc_fd_, text.data(), text.size()) != static_cast<ssize_t>(text.size())) {
    throw std::runtime_error("simulated leader: cannot write '" + line + "' to " + adc_link_ + ": " + std::strerror(errno));
  }
  std::string reply;
  const auto deadline = Clock::now() + options_.reply_timeout;
  while (reply.find('\n') == std::string::npos) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    pollfd pfd{adc_fd_, POLLIN, 0};
    if (left <= 0 || poll(&pfd, 1, static_cast<int>(left)) <= 0) {
      throw std::runtime_error("simulated leader: no answer to '" + line + "' on " + adc_link_ + " within " +
                               std::to_string(options_.reply_timeout.count()) + " ms" +
                               (sim_->exited() ? " (" + *sim_->exited() + ")" : std::string()));
    }
    char buf[256];
    const ssize_t n = ::read(adc_fd_, buf, sizeof buf);
    if (n > 0) reply.append(buf, static_cast<std::size_t>(n));
    else if (n == 0 || (errno != EAGAIN && errno != EINTR))
      throw std::runtime_error("simulated leader: its --adc-pty " + adc_link_ + " closed");
  }
  reply.resize(reply.find('\n'));
  if (reply != "ok") throw std::runtime_error("simulated leader: '" + line + "' refused: " + reply);
}

void PotLeaderSim::set_millivolts(int channel, int millivolts) {
  command("adc " + std::to_string(channel) + " " + std::to_string(millivolts));
}

void PotLeaderSim::set_counts(std::span<const int> counts) {
  if (counts.size() > static_cast<std::size_t>(kPotChannels)) {
    throw std::invalid_argument("expected at most " + std::to_string(kPotChannels) + " channels, got " + std::to_string(counts.size()));
  }
  for (std::size_t ch = 0; ch < counts.size(); ++ch) {
    if (counts[ch] < 0 || counts[ch] > kPotMaxCounts) {
      throw std::invalid_argument("channel " + std::to_string(ch) + ": expected counts 0..1023, got " + std::to_string(counts[ch]));
    }
    set_millivolts(static_cast<int>(ch), millivolts_for_counts(counts[ch]));
  }
}

std::array<int, kPotChannels> PotLeaderSim::set_angles(std::span<const double> q_rad, std::optional<double> gripper_open) {
  const auto c = calibration_.counts_for(q_rad, gripper_open);
  std::array<int, kPotChannels> counts{};
  for (int ch = 0; ch < kPotChannels; ++ch)
    counts[static_cast<std::size_t>(ch)] = std::clamp(static_cast<int>(std::lround(c[static_cast<std::size_t>(ch)])), 0, 1023);
  set_counts(counts);
  return counts;
}

}  // namespace telearm::input
