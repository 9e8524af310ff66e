// adc_inputs.cpp — ADC pin voltages from options, a script and a pty (see the header).
#include "adc_inputs.hpp"

#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "simulated_mcu.hpp"

extern "C" {
#include <avr_adc.h>
#include <sim_avr.h>
#include <sim_cycle_timers.h>
#include <sim_io.h>
#include <sim_irq.h>
}

namespace telearm::avrsim {
namespace {

constexpr std::size_t kMaxAdcLineBytes = 200;  // a command is ~15 bytes; longer is not one

std::runtime_error adc_sys_error(const std::string& what) {
  return std::runtime_error(what + ": " + std::strerror(errno));
}

std::vector<std::string> adc_split_ws(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> out;
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}

// A whole token as a non-negative integer; false on anything else ("12x", "-1", "1.5").
bool adc_parse_uint(const std::string& s, std::uint64_t& out) {
  if (s.empty()) return false;
  const auto* end = s.data() + s.size();
  const auto r = std::from_chars(s.data(), end, out);
  return r.ec == std::errc() && r.ptr == end;
}

AdcSetting checked_setting(const std::string& ch, const std::string& mv, const std::string& what) {
  std::uint64_t c = 0, v = 0;
  if (!adc_parse_uint(ch, c) || c >= static_cast<std::uint64_t>(kAdcChannelCount)) {
    throw std::runtime_error("expected an ADC channel 0.." + std::to_string(kAdcChannelCount - 1) + " in " +
                             what + ", got '" + ch + "'");
  }
  if (!adc_parse_uint(mv, v) || v > static_cast<std::uint64_t>(kAdcSupplyMillivolts)) {
    throw std::runtime_error("expected millivolts 0.." + std::to_string(kAdcSupplyMillivolts) +
                             " (AVcc) in " + what + ", got '" + mv + "'");
  }
  return {static_cast<int>(c), static_cast<int>(v)};
}

}  // namespace

AdcSetting parse_adc_assignment(const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos) {
    throw std::runtime_error("expected --adc CH=MILLIVOLTS (e.g. 0=2500), got '" + text + "'");
  }
  return checked_setting(text.substr(0, eq), text.substr(eq + 1), "--adc '" + text + "'");
}

AdcSetting parse_adc_command(const std::string& line) {
  const auto words = adc_split_ws(line);
  if (words.size() != 3 || words[0] != "adc") {
    throw std::runtime_error("expected 'adc CH MILLIVOLTS', got '" + line + "'");
  }
  return checked_setting(words[1], words[2], "'" + line + "'");
}

std::vector<AdcScriptEvent> load_adc_script(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open --adc-script '" + path + "': " + std::strerror(errno));
  std::vector<AdcScriptEvent> events;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    const std::string where = path + " line " + std::to_string(number);
    std::string text = line.substr(0, line.find('#'));
    const auto words = adc_split_ws(text);
    if (words.empty()) continue;
    if (words.size() != 3) {
      throw std::runtime_error(where + ": expected 't_ms ch millivolts', got '" + line + "'");
    }
    std::uint64_t t = 0;
    if (!adc_parse_uint(words[0], t)) {
      throw std::runtime_error(where + ": expected a time in ms (integer >= 0), got '" + words[0] + "'");
    }
    try {
      events.push_back({t, checked_setting(words[1], words[2], "'" + line + "'")});
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(where + ": " + e.what());
    }
  }
  std::stable_sort(events.begin(), events.end(),
                   [](const AdcScriptEvent& a, const AdcScriptEvent& b) { return a.t_ms < b.t_ms; });
  return events;
}

AdcInputs::AdcInputs(SimulatedMcu& mcu) : mcu_(mcu) {
  avr_t* avr = mcu.avr();
  avr->avcc = kAdcSupplyMillivolts;
  avr->aref = kAdcSupplyMillivolts;
  avr->vcc = kAdcSupplyMillivolts;
  if (!avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0)) {
    throw std::runtime_error("MCU " + mcu.mcu_name() + " has no ADC (needed by --adc, --adc-script, --adc-pty)");
  }
}

void AdcInputs::set(const AdcSetting& s) {
  avr_irq_t* irq = avr_io_getirq(mcu_.avr(), AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + s.channel);
  avr_raise_irq(irq, static_cast<std::uint32_t>(s.millivolts));
  ++applied_;
}

void AdcInputs::schedule(std::vector<AdcScriptEvent> events) {
  script_ = std::move(events);
  next_ = 0;
  if (script_.empty()) return;
  // A cycle timer, so each event lands at its exact simulated instant whatever the pacing does.
  const std::uint64_t hz = mcu_.f_cpu_hz();
  const std::uint64_t first = script_.front().t_ms * hz / 1000;
  const std::uint64_t now = mcu_.cycle();
  avr_cycle_timer_register(mcu_.avr(), first > now ? first - now : 1, on_timer, this);
}

std::uint64_t AdcInputs::on_timer(avr_t*, std::uint64_t when, void* param) {
  auto* self = static_cast<AdcInputs*>(param);
  const std::uint64_t hz = self->mcu_.f_cpu_hz();
  while (self->next_ < self->script_.size() && self->script_[self->next_].t_ms * hz / 1000 <= when) {
    self->set(self->script_[self->next_].setting);
    ++self->next_;
  }
  if (self->next_ >= self->script_.size()) return 0;  // done: no further timer
  return std::max(when + 1, self->script_[self->next_].t_ms * hz / 1000);
}

// ---- AdcPty ---------------------------------------------------------------------------------

AdcPty::AdcPty(AdcInputs& inputs, const std::string& link) : inputs_(inputs), link_(link) {
  int slave_fd = -1;
  std::array<char, 256> name{};
  if (openpty(&master_fd_, &slave_fd, name.data(), nullptr, nullptr) != 0) throw adc_sys_error("openpty (--adc-pty)");
  pty_path_ = name.data();
  // Raw: the host writes lines and reads replies byte for byte, no echo, no CR/LF mangling.
  termios tio{};
  if (tcgetattr(slave_fd, &tio) != 0) throw adc_sys_error("tcgetattr on " + pty_path_);
  cfmakeraw(&tio);
  tio.c_cc[VMIN] = 1;
  tio.c_cc[VTIME] = 0;
  if (tcsetattr(slave_fd, TCSANOW, &tio) != 0) throw adc_sys_error("tcsetattr on " + pty_path_);
  close(slave_fd);  // as the UART bridge: only the master, so a host's hang-up is seen
  const int fl = fcntl(master_fd_, F_GETFL);
  if (fl < 0 || fcntl(master_fd_, F_SETFL, fl | O_NONBLOCK) != 0) throw adc_sys_error("fcntl O_NONBLOCK");
  if (fcntl(master_fd_, F_SETFD, FD_CLOEXEC) != 0) throw adc_sys_error("fcntl FD_CLOEXEC");
  link_guard_ = std::make_unique<PtyLink>(link, pty_path_);
}

AdcPty::~AdcPty() {
  link_guard_.reset();
  if (master_fd_ >= 0) close(master_fd_);
}

void AdcPty::handle_line(const std::string& raw) {
  std::string line = raw;
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (adc_split_ws(line).empty()) return;  // blank lines are not commands
  ++commands_;
  try {
    inputs_.set(parse_adc_command(line));
    replies_ += "ok\n";
  } catch (const std::runtime_error& e) {
    ++errors_;
    replies_ += std::string("error: ") + e.what() + "\n";
  }
}

void AdcPty::service() {
  pollfd pfd{master_fd_, POLLIN, 0};
  connected_ = poll(&pfd, 1, 0) >= 0 && (pfd.revents & POLLHUP) == 0;
  if (!connected_) {
    discarding_ = false;
    pending_.clear();  // a half line from a host that went away is not finished by the next one
    replies_.clear();
    return;
  }
  std::array<char, 512> buf{};
  for (;;) {
    const ssize_t n = read(master_fd_, buf.data(), buf.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    for (ssize_t i = 0; i < n; ++i) {
      const char c = buf[static_cast<std::size_t>(i)];
      if (c == '\n') {
        if (discarding_) {
          ++commands_;
          ++errors_;
          replies_ += "error: expected 'adc CH MILLIVOLTS', got a line longer than " +
                      std::to_string(kMaxAdcLineBytes) + " bytes\n";
        } else {
          handle_line(pending_);
        }
        pending_.clear();
        discarding_ = false;
      } else if (pending_.size() < kMaxAdcLineBytes) {
        pending_ += c;
      } else {
        discarding_ = true;
      }
    }
  }
  while (!replies_.empty()) {
    const ssize_t n = write(master_fd_, replies_.data(), replies_.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;  // EAGAIN: the host is not reading; keep the rest
    replies_.erase(0, static_cast<std::size_t>(n));
  }
}

}  // namespace telearm::avrsim
