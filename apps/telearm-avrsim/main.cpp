// main.cpp — telearm-avrsim: the real arm-controller firmware running in simavr as a simulated arm.
//
// Loads a firmware ELF into libsimavr, bridges USART0 to a pty of its own, paces simulated time
// to the wall clock and reports the servo pulses it measures on the pins as JSON lines:
//   line 1: {"event":"ready","pty":"/dev/pts/N",...}          (the host opens "pty")
//   then  : {"event":"pulses","t_s":..,"pulse_us":[6],"period_us":[6][,"measured_deg":[6]]}
//   last  : {"event":"stop","reason":..,...}
// ADC pins (a potentiometer leader, docs/input-pot-leader.md): --adc CH=MV, --adc-script FILE,
// --adc-pty LINK.
// Diagnostics go to stderr; stdout carries only JSON lines. Reference: docs/avrsim.md.
#include <poll.h>
#include <signal.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "adc_inputs.hpp"
#include "eeprom_image.hpp"
#include "json_line_writer.hpp"
#include "pty_link.hpp"
#include "servo_pin_monitor.hpp"
#include "simulated_mcu.hpp"
#include "uart_pty_bridge.hpp"
#include "wall_clock_pacer.hpp"

extern "C" {
#include <sim_avr.h>
#include <sim_cycle_timers.h>
#include <sim_vcd_file.h>
}

// simavr allocates its cores, IRQs and ELF symbol tables without ever freeing them (it has no
// teardown API for most of it); under LeakSanitizer those are not our leaks.
extern "C" const char* __lsan_default_suppressions() { return "leak:libsimavr\nleak:libelf\n"; }

namespace {

using telearm::avrsim::kServoChannelTable;

volatile std::sig_atomic_t g_stop_signal = 0;
void on_stop_signal(int sig) { g_stop_signal = sig; }

struct Options {
  std::string elf;
  std::string mcu = "atmega328p";
  std::uint32_t f_cpu_hz = 16000000;
  double speed = 1.0;
  double report_hz = 50.0;
  double duration_s = 0.0;
  bool exit_on_stdin_eof = false;
  std::string vcd_path;
  std::string pty_link;
  std::string eeprom_path;
  int simavr_log_level = 2;  // LOG_ERROR
  bool servo_model = false;
  telearm::avrsim::ServoResponseParams servo;
  std::vector<std::string> adc;
  std::string adc_script;
  std::string adc_pty_link;
};

struct ReportTimer {
  telearm::avrsim::ServoPinMonitor* monitor = nullptr;
  telearm::avrsim::JsonLineWriter* out = nullptr;
  avr_cycle_count_t period_cycles = 0;
};

// A simavr cycle timer, so reports fall at exact simulated instants whatever the pacing does.
avr_cycle_count_t on_report_timer(avr_t*, avr_cycle_count_t when, void* param) {
  auto* timer = static_cast<ReportTimer*>(param);
  timer->out->write_report(timer->monitor->report_line());
  return when + timer->period_cycles;
}

void add_options(CLI::App& app, Options& o) {
  auto* elf = app.add_option("--elf", o.elf, "Firmware ELF to run (AVR, built by avr-gcc)");
#ifdef TELEARM_AVRSIM_DEFAULT_ELF
  o.elf = TELEARM_AVRSIM_DEFAULT_ELF;
  elf->capture_default_str();
#else
  elf->required();
#endif
  app.add_option("--mcu", o.mcu, "simavr MCU name, unless the ELF's .mmcu section names one")
      ->capture_default_str();
  app.add_option("--freq", o.f_cpu_hz, "CPU clock in Hz, unless the ELF's .mmcu section sets one")
      ->capture_default_str()
      ->check(CLI::Range(1000u, 100000000u));
  app.add_option("--speed", o.speed, "Simulated seconds per wall second; 0 = as fast as possible")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1000.0));
  app.add_option("--report-hz", o.report_hz, "Rate of \"pulses\" lines in simulated time; 0 = none")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 10000.0));
  app.add_option("--duration-s", o.duration_s, "Stop after this much simulated time; 0 = run until stopped")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_flag("--exit-on-stdin-eof", o.exit_on_stdin_eof,
               "Stop when stdin reaches end of file (so the simulator dies with its parent)");
  app.add_option("--vcd", o.vcd_path, "Write a VCD trace of the six servo pins to this file");
  app.add_option("--eeprom", o.eeprom_path,
                 "Raw EEPROM image: loaded at start if it exists, written back at exit (like a real board)");
  app.add_option("--pty-link", o.pty_link,
                 "Also make this path a symlink to the pty (for humans and tools; removed at exit)");
  app.add_option("--simavr-log", o.simavr_log_level, "simavr log level to stderr (0 none, 2 errors, 3 warnings, 4 trace, 5 debug)")
      ->capture_default_str()
      ->check(CLI::Range(0, 5));
  app.add_option("--adc", o.adc,
                 "Initial voltage on an ADC pin, CH=MILLIVOLTS (CH 0..7, 0..5000 mV against AVcc 5000 mV); repeatable");
  app.add_option("--adc-script", o.adc_script,
                 "ADC changes at simulated times: lines \"t_ms ch millivolts\", '#' comments");
  app.add_option("--adc-pty", o.adc_pty_link,
                 "A second pty, symlinked at this path, taking lines \"adc CH MILLIVOLTS\" (answers ok / error: ...)");
  app.add_flag("--servo-model", o.servo_model,
               "Add \"measured_deg\": hobby-servo response (rate-limited first-order) per channel");
  app.add_option("--servo-s-per-60deg", o.servo.seconds_per_60deg, "Servo rated speed, seconds per 60 degrees")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--servo-tau-s", o.servo.time_constant_s, "Servo position-loop time constant, seconds")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--servo-min-pulse-us", o.servo.min_pulse_us, "Pulse width for 0 degrees")->capture_default_str();
  app.add_option("--servo-max-pulse-us", o.servo.max_pulse_us, "Pulse width for the full range")->capture_default_str();
  app.add_option("--servo-range-deg", o.servo.range_deg, "Servo travel, degrees")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--servo-initial-deg", o.servo.initial_deg, "Horn angle at power-on, degrees")
      ->capture_default_str();
}

nlohmann::ordered_json channels_json() {
  nlohmann::ordered_json list = nlohmann::ordered_json::array();
  for (const auto& ch : kServoChannelTable)
    list.push_back({{"name", ch.name}, {"arduino_pin", ch.arduino_pin},
                    {"pin", std::string("P") + ch.port + std::to_string(ch.bit)}});
  return list;
}

int run(const Options& o) {
  telearm::avrsim::JsonLineWriter out;
  telearm::avrsim::SimulatedMcu mcu({o.elf, o.mcu, o.f_cpu_hz, o.simavr_log_level});
  if (!mcu.notes().empty()) std::fprintf(stderr, "telearm-avrsim: %s\n", mcu.notes().c_str());

  // Before the first instruction: the firmware reads its stored CONFIG at boot.
  const bool eeprom_loaded =
      !o.eeprom_path.empty() && telearm::avrsim::load_eeprom_image(o.eeprom_path, mcu.eeprom());
  telearm::avrsim::UartPtyBridge bridge(mcu, '0');
  // The stable name is optional sugar: the pty path in the ready line is the contract, and a
  // per-instance path (not a fixed one like uart_pty's /tmp/simavr-uart0) keeps instances apart.
  telearm::avrsim::PtyLink link(o.pty_link, bridge.pty_path());
  std::optional<telearm::avrsim::ServoResponseParams> model;
  if (o.servo_model) model = o.servo;
  telearm::avrsim::ServoPinMonitor monitor(mcu, model);

  // ADC pins: initial values before the first instruction, then the script and the pty.
  std::unique_ptr<telearm::avrsim::AdcInputs> adc;
  std::unique_ptr<telearm::avrsim::AdcPty> adc_pty;
  if (!o.adc.empty() || !o.adc_script.empty() || !o.adc_pty_link.empty()) {
    adc = std::make_unique<telearm::avrsim::AdcInputs>(mcu);
    for (const auto& a : o.adc) adc->set(telearm::avrsim::parse_adc_assignment(a));
    if (!o.adc_script.empty()) adc->schedule(telearm::avrsim::load_adc_script(o.adc_script));
    if (!o.adc_pty_link.empty()) adc_pty = std::make_unique<telearm::avrsim::AdcPty>(*adc, o.adc_pty_link);
  }

  // Set up before the first instruction so the trace starts at reset; simavr flushes it from its
  // own cycle timer.
  std::unique_ptr<avr_vcd_t> vcd;
  if (!o.vcd_path.empty()) {
    vcd = std::make_unique<avr_vcd_t>();
    if (avr_vcd_init(mcu.avr(), o.vcd_path.c_str(), vcd.get(), 100000) != 0)
      throw std::runtime_error("cannot create VCD file '" + o.vcd_path + "'");
    for (const auto& ch : kServoChannelTable)
      avr_vcd_add_signal(vcd.get(), mcu.port_pin_irq(ch.port, ch.bit), 1, ch.name);
    avr_vcd_start(vcd.get());
  }

  ReportTimer report{&monitor, &out, 0};
  if (o.report_hz > 0.0) {
    report.period_cycles = std::max<avr_cycle_count_t>(
        1, static_cast<avr_cycle_count_t>(std::llround(mcu.f_cpu_hz() / o.report_hz)));
    avr_cycle_timer_register(mcu.avr(), report.period_cycles, on_report_timer, &report);
  }

  nlohmann::ordered_json ready = {{"event", "ready"},
                                  {"pty", bridge.pty_path()},
                                  {"elf", std::filesystem::absolute(o.elf).string()},
                                  {"mcu", mcu.mcu_name()},
                                  {"f_cpu", mcu.f_cpu_hz()},
                                  {"speed", o.speed},
                                  {"report_hz", o.report_hz},
                                  {"servo_model", o.servo_model},
                                  {"pid", getpid()},
                                  {"channels", channels_json()}};
  if (!o.pty_link.empty()) ready["pty_link"] = o.pty_link;
  if (adc_pty) ready["adc_pty"] = {{"pty", adc_pty->pty_path()}, {"link", adc_pty->link()}};
  if (!o.eeprom_path.empty()) ready["eeprom"] = {{"path", o.eeprom_path}, {"loaded", eeprom_loaded}};
  if (!out.write_required(ready.dump())) return 1;

  // Run in slices of 0.5 ms simulated time: between slices the pty is serviced (so a byte waits
  // at most one slice, a few UART byte-times) and the pacer may sleep.
  const std::uint64_t slice_cycles = std::max<std::uint64_t>(1, mcu.f_cpu_hz() / 2000);
  const std::uint64_t end_cycle =
      o.duration_s > 0.0 ? static_cast<std::uint64_t>(std::llround(o.duration_s * mcu.f_cpu_hz())) : 0;
  telearm::avrsim::WallClockPacer pacer(o.speed);
  const auto wall_start = telearm::avrsim::WallClockPacer::Clock::now();
  pacer.start(mcu.time_s(), wall_start);
  bool stdin_open = o.exit_on_stdin_eof;
  bool warned_lag = false;
  std::string reason;
  int exit_code = 0;

  while (reason.empty()) {
    std::uint64_t target = mcu.cycle() + slice_cycles;
    if (end_cycle) target = std::min(target, end_cycle);
    const auto state = mcu.run_until(target);
    if (state == telearm::avrsim::SimulatedMcu::State::done) {
      reason = "firmware_done";
      std::fprintf(stderr, "telearm-avrsim: the firmware stopped (sleep with interrupts off) at t=%.6f s\n",
                   mcu.time_s());
      break;
    }
    if (state == telearm::avrsim::SimulatedMcu::State::crashed) {
      reason = "firmware_crashed";
      exit_code = 3;
      std::fprintf(stderr, "telearm-avrsim: the firmware crashed at t=%.6f s (pc 0x%x)\n", mcu.time_s(),
                   static_cast<unsigned>(mcu.avr()->pc));
      break;
    }
    if (end_cycle && mcu.cycle() >= end_cycle) reason = "duration";

    // Sleep while ahead of the wall clock, waking early for pty traffic, stdin or a signal.
    double wait_s = 0.0;
    do {
      bridge.service();
      if (adc_pty) adc_pty->service();
      if (g_stop_signal) reason = "signal";
      if (out.broken()) reason = "stdout_closed";
      if (!reason.empty()) break;
      wait_s = pacer.wait_s(mcu.time_s(), telearm::avrsim::WallClockPacer::Clock::now());
      if (pacer.rebase_count() == 1 && !warned_lag) {
        // Once: a host too slow for --speed makes every timeout in the firmware run slow too.
        warned_lag = true;
        std::fprintf(stderr,
                     "telearm-avrsim: simulation fell more than 0.25 s behind the wall clock at t=%.3f s "
                     "(host too slow for --speed %g?); continuing from there, counted in pacer_rebases\n",
                     mcu.time_s(), o.speed);
      }
      std::vector<pollfd> fds;
      if (bridge.wait_fd() >= 0) fds.push_back({bridge.wait_fd(), bridge.wait_events(), 0});
      if (adc_pty && adc_pty->wait_fd() >= 0) fds.push_back({adc_pty->wait_fd(), POLLIN, 0});
      if (stdin_open) fds.push_back({STDIN_FILENO, POLLIN, 0});
      if (fds.empty() && wait_s <= 0.0) break;
      const auto ns = static_cast<long>(std::min(wait_s, 0.05) * 1e9);
      timespec ts{ns / 1000000000L, ns % 1000000000L};
      const int n = ppoll(fds.data(), fds.size(), &ts, nullptr);
      if (n > 0 && stdin_open) {
        const pollfd& in = fds.back();
        if (in.revents & (POLLIN | POLLHUP | POLLERR)) {
          char sink[256];
          const ssize_t got = ::read(STDIN_FILENO, sink, sizeof sink);  // stdin content is ignored
          if (got == 0 || (got < 0 && errno != EINTR && errno != EAGAIN)) {
            stdin_open = false;
            reason = "stdin_eof";
          }
        }
      }
    } while (wait_s > 0.0 && reason.empty());
  }

  if (vcd) avr_vcd_close(vcd.get());
  if (!o.eeprom_path.empty()) {
    try {
      telearm::avrsim::save_eeprom_image(o.eeprom_path, mcu.eeprom());
    } catch (const std::exception& e) {
      std::fprintf(stderr, "telearm-avrsim: error: %s\n", e.what());
      exit_code = 2;
    }
  }
  const auto wall_s = std::chrono::duration<double>(telearm::avrsim::WallClockPacer::Clock::now() - wall_start).count();
  const auto& st = bridge.stats();
  const auto cycle_time = [&](std::uint64_t cycle) -> nlohmann::ordered_json {
    if (cycle == 0) return nullptr;
    return std::round(static_cast<double>(cycle) / mcu.f_cpu_hz() * 1e7) / 1e7;
  };
  nlohmann::ordered_json stop = {{"event", "stop"},
                                       {"reason", reason},
                                       {"t_s", std::round(mcu.time_s() * 1e6) / 1e6},
                                       {"wall_s", std::round(wall_s * 1e6) / 1e6},
                                       {"bytes_to_mcu", st.bytes_to_mcu},
                                       {"bytes_from_mcu", st.bytes_from_mcu},
                                       {"bytes_dropped_no_host", st.bytes_dropped_no_host},
                                       {"bytes_dropped_overflow", st.bytes_dropped_overflow},
                                       {"first_byte_to_mcu_t_s", cycle_time(st.first_to_mcu_cycle)},
                                       {"last_byte_from_mcu_t_s", cycle_time(st.last_from_mcu_cycle)},
                                       {"reports_dropped", out.dropped()},
                                       {"pacer_rebases", pacer.rebase_count()}};
  if (adc) stop["adc_changes"] = adc->applied();
  if (adc_pty) stop["adc_pty_errors"] = adc_pty->errors();
  out.write_required(stop.dump());
  return exit_code;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "telearm-avrsim: runs arm-controller firmware in simavr as a simulated arm.\n"
      "USART0 is bridged to a new pty; the first stdout line is a JSON \"ready\" event with its\n"
      "path. Then JSON \"pulses\" lines report the servo pulses measured on pins 3,5,6,9,10,11."};
  Options options;
  add_options(app, options);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  struct sigaction sa{};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);  // a closed stdout is handled as a stop reason, not a crash

  try {
    return run(options);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "telearm-avrsim: error: %s\n", e.what());
    return 2;
  }
}
