// adc_inputs.hpp — voltages on the simulated MCU's ADC pins: initial values (--adc CH=MV), a
// script applied at simulated instants (--adc-script FILE) and a second pty taking "adc CH MV"
// lines at any time (--adc-pty LINK). This is how tests move a simulated potentiometer leader.
//
// simavr's ADC converts the millivolts last raised on ADC_IRQ_ADC0 + ch against its reference
// (AVcc here), so AVcc and AREF are set to 5000 mV, a Uno's supply.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "pty_link.hpp"

struct avr_t;

namespace telearm::avrsim {

class SimulatedMcu;

constexpr int kAdcChannelCount = 8;      // ATmega328P ADC0..ADC7 (A0..A5 on a Uno, 6/7 on TQFP)
constexpr int kAdcSupplyMillivolts = 5000;  // AVcc = AREF

struct AdcSetting {
  int channel = 0;
  int millivolts = 0;
};

struct AdcScriptEvent {
  std::uint64_t t_ms = 0;  // simulated time since reset
  AdcSetting setting;
};

// "CH=MILLIVOLTS" (the --adc option). Throws std::runtime_error naming what was expected.
AdcSetting parse_adc_assignment(const std::string& text);
// One "adc CH MILLIVOLTS" command line (the --adc-pty protocol), without its newline.
AdcSetting parse_adc_command(const std::string& line);
// A script: lines "t_ms ch millivolts", '#' starts a comment, blank lines are skipped. Sorted
// by time (stable: same-time lines apply in file order). Throws naming the file and the line.
std::vector<AdcScriptEvent> load_adc_script(const std::string& path);

class AdcInputs {
 public:
  explicit AdcInputs(SimulatedMcu& mcu);
  AdcInputs(const AdcInputs&) = delete;
  AdcInputs& operator=(const AdcInputs&) = delete;

  // Applies now. The setting must be valid (the parsers above check it).
  void set(const AdcSetting& s);
  // Applies each event at its simulated time (a simavr cycle timer; events already due at once).
  void schedule(std::vector<AdcScriptEvent> events);
  [[nodiscard]] std::uint64_t applied() const { return applied_; }

 private:
  static std::uint64_t on_timer(avr_t* avr, std::uint64_t when, void* param);
  SimulatedMcu& mcu_;
  std::vector<AdcScriptEvent> script_;
  std::size_t next_ = 0;
  std::uint64_t applied_ = 0;
};

// The --adc-pty: a pty of its own (symlinked at `link`) that takes "adc CH MILLIVOLTS\n" lines
// and answers each with "ok\n" or "error: ...\n". Serviced from the run loop, like the UART.
class AdcPty {
 public:
  AdcPty(AdcInputs& inputs, const std::string& link);
  ~AdcPty();
  AdcPty(const AdcPty&) = delete;
  AdcPty& operator=(const AdcPty&) = delete;

  [[nodiscard]] const std::string& pty_path() const { return pty_path_; }
  [[nodiscard]] const std::string& link() const { return link_; }
  void service();
  // For the run loop's poll: the master while a host has the slave open, else -1 (a hung-up
  // master polls readable forever).
  [[nodiscard]] int wait_fd() const { return connected_ ? master_fd_ : -1; }
  [[nodiscard]] std::uint64_t commands() const { return commands_; }
  [[nodiscard]] std::uint64_t errors() const { return errors_; }

 private:
  void handle_line(const std::string& line);
  AdcInputs& inputs_;
  int master_fd_ = -1;
  std::string pty_path_;
  std::string link_;
  std::unique_ptr<PtyLink> link_guard_;
  bool connected_ = false;
  bool discarding_ = false;  // inside an overlong line: skipped up to its newline
  std::string pending_;
  std::string replies_;
  std::uint64_t commands_ = 0;
  std::uint64_t errors_ = 0;
};

}  // namespace telearm::avrsim
