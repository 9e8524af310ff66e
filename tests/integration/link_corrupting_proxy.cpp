// link_corrupting_proxy.cpp — the two proxy directions; each re-frames the byte stream with the
// codec's own parser, then decides per frame (seeded RNG) what the other side receives.
#include "link_corrupting_proxy.hpp"

#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <deque>
#include <cstring>
#include <stdexcept>

namespace telearm::test {
namespace {

namespace proto = telearm::protocol;

std::vector<std::uint8_t> frame_bytes(const proto::Frame& f) {
  std::vector<std::uint8_t> b(proto::kMaxFrameSize);
  b.resize(proto::encode_frame(f, b.data(), b.size()));
  return b;
}

void make_raw(int fd) {
  termios t{};
  if (tcgetattr(fd, &t) == 0) {
    cfmakeraw(&t);
    tcsetattr(fd, TCSANOW, &t);
  }
}

}  // namespace

CorruptingPtyProxy::CorruptingPtyProxy(const std::string& device_pty, std::uint64_t seed, double host_rate, double device_rate)
    : host_rate_(host_rate), device_rate_(device_rate), host_rng_(seed), device_rng_(seed ^ 0x9E3779B97F4A7C15ull) {
  int slave = -1;
  char name[256];
  if (openpty(&master_fd_, &slave, name, nullptr, nullptr) != 0) throw std::runtime_error("openpty failed");
  make_raw(slave);
  slave_path_ = name;
  slave_keep_fd_ = slave;  // held open so the master never sees a hang-up between host sessions
  device_fd_ = open(device_pty.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (device_fd_ < 0) throw std::runtime_error("open " + device_pty + ": " + std::strerror(errno));
  make_raw(device_fd_);
  up_ = std::thread([this] { host_to_device(); });
  down_ = std::thread([this] { device_to_host(); });
}

CorruptingPtyProxy::~CorruptingPtyProxy() {
  stop_ = true;
  up_.join();
  down_.join();
  close(master_fd_);
  close(slave_keep_fd_);
  close(device_fd_);
}

ProxyCounts CorruptingPtyProxy::counts() const {
  std::lock_guard lock(mu_);
  return counts_;
}

std::optional<proto::Telemetry> CorruptingPtyProxy::device_telemetry() const {
  std::lock_guard lock(mu_);
  return telemetry_;
}

void CorruptingPtyProxy::write_all(int fd, const std::vector<std::uint8_t>& bytes) {
  std::size_t done = 0;
  while (done < bytes.size() && !stop_) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
    } else if (n < 0 && errno != EINTR && errno != EAGAIN) {
      return;
    } else {
      pollfd p{fd, POLLOUT, 0};
      poll(&p, 1, 20);
    }
  }
}

// Could this frame, if accepted, change what the servos do? (Anything that decodes as a
// command other than IDENTIFY / HEARTBEAT / CONFIG_GET.)
bool harmful(const proto::Frame& f) {
  switch (static_cast<proto::MsgType>(f.type)) {
    case proto::MsgType::kSetTargets: { proto::SetTargets m; return proto::decode(f, m) == proto::DecodeStatus::kOk; }
    case proto::MsgType::kArm: { proto::Arm m; return proto::decode(f, m) == proto::DecodeStatus::kOk; }
    case proto::MsgType::kDisarm: { proto::Disarm m; return proto::decode(f, m) == proto::DecodeStatus::kOk; }
    case proto::MsgType::kEstop: { proto::Estop m; return proto::decode(f, m) == proto::DecodeStatus::kOk; }
    case proto::MsgType::kReset: { proto::Reset m; return proto::decode(f, m) == proto::DecodeStatus::kOk; }
    case proto::MsgType::kConfigSet: { proto::ConfigSet m; return proto::decode(f, m) == proto::DecodeStatus::kOk; }
    default: return false;
  }
}

void CorruptingPtyProxy::host_to_device() {
  proto::FrameParser parser;
  proto::FrameParser shadow;
  std::deque<std::vector<std::uint8_t>> recent_intact;  // the host's last frames, as sent
  std::vector<std::uint8_t> previous;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto handle = [&](const proto::Frame& f) {
    std::vector<std::uint8_t> b = frame_bytes(f);
    std::vector<std::uint8_t> out;
    std::lock_guard lock(mu_);
    ++counts_.host_frames;
    auto& rng = host_rng_;
    const double r = u(rng);
    const double k = corrupting_ && r < host_rate_ ? r / host_rate_ : 1.0;  // which disturbance, uniform in [0,1)
    auto pick = [&](std::size_t lo, std::size_t hi) { return std::uniform_int_distribution<std::size_t>(lo, hi)(rng); };
    bool intact = false;
    if (k < 0.25) {  // 1..3 bit flips anywhere (CRC-32C detects every such error)
      // Distinct bits: flipping one bit twice would give back the intact frame.
      const std::size_t flips = pick(1, 3);
      std::size_t bits[3] = {};
      for (std::size_t i = 0; i < flips; ++i) {
        std::size_t bit;
        do bit = pick(0, b.size() * 8 - 1);
        while (std::find(bits, bits + i, bit) != bits + i);
        bits[i] = bit;
        b[bit / 8] = static_cast<std::uint8_t>(b[bit / 8] ^ (1u << (bit % 8)));
      }
      out = b;
      ++counts_.flips;
    } else if (k < 0.35) {  // a burst of random bytes
      const std::size_t at = pick(0, b.size() - 1), len = pick(2, 6);
      for (std::size_t i = at; i < std::min(b.size(), at + len); ++i) b[i] = static_cast<std::uint8_t>(pick(0, 255));
      out = b;
      ++counts_.bursts;
    } else if (k < 0.50) {
      ++counts_.drops;
    } else if (k < 0.62) {
      out.assign(b.begin(), b.begin() + static_cast<long>(pick(1, b.size() - 1)));
      ++counts_.truncations;
    } else if (k < 0.77 && !previous.empty()) {  // head of the previous frame + tail of this one
      const std::size_t cut = pick(1, std::min(previous.size(), b.size()) - 1);
      out.assign(previous.begin(), previous.begin() + static_cast<long>(cut));
      out.insert(out.end(), b.begin() + static_cast<long>(cut), b.end());
      ++counts_.splices;
      if (out == b) intact = true;  // identical heads: the splice is the frame itself
    } else if (k < 0.89) {
      out = b;
      out.insert(out.end(), b.begin(), b.end());
      counts_.host_intact_delivered += 1;  // the second copy; the first is counted below
      intact = true;
      ++counts_.duplicates;
    } else if (k < 1.0) {  // junk before an intact frame, start bytes included
      const std::size_t len = pick(1, 12);
      for (std::size_t i = 0; i < len; ++i)
        out.push_back(pick(0, 3) == 0 ? proto::kStartByte : static_cast<std::uint8_t>(pick(0, 255)));
      out.insert(out.end(), b.begin(), b.end());
      intact = true;
      ++counts_.junk_runs;
    } else {
      out = b;
      intact = true;
    }
    // A burst may rewrite bytes with their own values, a splice may take an identical head: what
    // reaches the device unchanged is intact, whatever was attempted.
    if (!intact && out == frame_bytes(f)) intact = true;
    if (intact) ++counts_.host_intact_delivered;
    else ++counts_.host_corrupted;
    previous = frame_bytes(f);
    {
      // Every frame the host sent, corrupted or not: a corrupted attempt can still hand the
      // device the original (a truncation that drops a final 0xA5 is completed by the next
      // frame's start byte), and that is the host's frame, not a collision.
      recent_intact.push_back(previous);
      // A corrupted LEN makes the parser hold up to a maximal frame of following bytes before
      // its rescan releases the intact frames inside: they surface several frames late.
      if (recent_intact.size() > 64) recent_intact.pop_front();
    }
    auto shadow_frame = [&](const proto::Frame& g) {
      ++counts_.shadow_frames;
      const auto gb = frame_bytes(g);
      for (const auto& known : recent_intact)
        if (known == gb) {
          ++counts_.shadow_host_frames;
          return;
        }
      ++counts_.collisions;
      if (harmful(g)) ++counts_.harmful_collisions;
      if (counts_.collisions <= 5) {
        char hex[8];
        counts_.collision_log += "type 0x";
        std::snprintf(hex, sizeof hex, "%02x", g.type);
        counts_.collision_log += hex;
        counts_.collision_log += ":";
        for (auto byte : gb) {
          std::snprintf(hex, sizeof hex, " %02x", byte);
          counts_.collision_log += hex;
        }
        counts_.collision_log += "; ";
      }
    };
    for (auto byte : out) {
      if (shadow.feed(byte) == proto::ParseStatus::kFrame) shadow_frame(shadow.frame());
      while (shadow.pending())
        if (shadow.poll() == proto::ParseStatus::kFrame) shadow_frame(shadow.frame());
    }
    if (!out.empty()) {
      mu_.unlock();
      write_all(device_fd_, out);
      mu_.lock();
    }
  };
  while (!stop_) {
    pollfd p{master_fd_, POLLIN, 0};
    if (poll(&p, 1, 20) <= 0) continue;
    std::uint8_t buf[512];
    const ssize_t n = read(master_fd_, buf, sizeof buf);
    if (n <= 0) continue;
    for (ssize_t i = 0; i < n; ++i) {
      if (parser.feed(buf[i]) == proto::ParseStatus::kFrame) handle(parser.frame());
      while (parser.pending())
        if (parser.poll() == proto::ParseStatus::kFrame) handle(parser.frame());
    }
  }
}

void CorruptingPtyProxy::device_to_host() {
  proto::FrameParser parser;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto handle = [&](const proto::Frame& f) {
    std::vector<std::uint8_t> b = frame_bytes(f);
    {
      std::lock_guard lock(mu_);
      ++counts_.device_frames;
      proto::Telemetry t;
      if (proto::decode(f, t) == proto::DecodeStatus::kOk) {
        telemetry_ = t;
        counts_.device_states_seen_mask |= 1ull << static_cast<unsigned>(t.state);
      }
      const double r = u(device_rng_);
      if (corrupting_ && r < device_rate_) {
        ++counts_.device_corrupted;
        const double k = r / device_rate_;
        if (k < 0.4) {
          const std::size_t bit = std::uniform_int_distribution<std::size_t>(0, b.size() * 8 - 1)(device_rng_);
          b[bit / 8] = static_cast<std::uint8_t>(b[bit / 8] ^ (1u << (bit % 8)));
        } else if (k < 0.7) {
          b.clear();
        } else {
          b.resize(std::uniform_int_distribution<std::size_t>(1, b.size() - 1)(device_rng_));
        }
      }
    }
    if (!b.empty()) write_all(master_fd_, b);
  };
  while (!stop_) {
    pollfd p{device_fd_, POLLIN, 0};
    if (poll(&p, 1, 20) <= 0) continue;
    std::uint8_t buf[512];
    const ssize_t n = read(device_fd_, buf, sizeof buf);
    if (n <= 0) continue;
    for (ssize_t i = 0; i < n; ++i) {
      if (parser.feed(buf[i]) == proto::ParseStatus::kFrame) handle(parser.frame());
      while (parser.pending())
        if (parser.poll() == proto::ParseStatus::kFrame) handle(parser.frame());
    }
  }
}

}  // namespace telearm::test
