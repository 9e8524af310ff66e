// simulated_mcu.cpp — ELF loading and the run loop step on top of libsimavr (see the header).
#include "simulated_mcu.hpp"

#include <cerrno>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <stdexcept>

extern "C" {
#include <avr_eeprom.h>
#include <avr_extint.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
}

namespace telearm::avrsim {
namespace {

int g_log_level = LOG_ERROR;

// simavr's default logger prints everything above LOG_ERROR to stdout, and messages logged
// without an avr_t (ELF loading) at every level; stdout carries our JSON lines, so route all of
// it to stderr and filter by our level.
void stderr_logger(avr_t* avr, const int level, const char* format, va_list ap) {
  const int threshold = avr ? avr->log : g_log_level;
  if (level <= threshold) std::vfprintf(stderr, format, ap);
}

// simavr's default sleep callback usleep()s whenever the firmware sleeps, a crude real-time
// pacing that would fight ours (and make --speed 0 slow). Sleeping costs no wall time here.
void no_wall_sleep(avr_t*, avr_cycle_count_t) {}

void check_elf_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw std::runtime_error("cannot open firmware ELF '" + path + "': " + std::strerror(errno) +
                             " (expected an AVR ELF built by avr-gcc, e.g. "
                             "build/release/firmware/telearm_fw.elf; pass --elf PATH)");
  }
  // Check the header ourselves: simavr would happily load an x86 ELF's bytes as AVR code.
  unsigned char header[20] = {};
  in.read(reinterpret_cast<char*>(header), sizeof header);
  if (in.gcount() != sizeof header || std::memcmp(header, "\x7f" "ELF", 4) != 0) {
    throw std::runtime_error("'" + path + "' is not an ELF file (expected the .elf that avr-gcc links, "
                             "not a .hex or .bin; pass --elf PATH)");
  }
  constexpr unsigned kElfClass32 = 1, kElfDataLsb = 1, kEmAvr = 83;
  const unsigned machine = header[18] | (header[19] << 8u);
  if (header[4] != kElfClass32 || header[5] != kElfDataLsb || machine != kEmAvr) {
    throw std::runtime_error("'" + path + "' is an ELF for another architecture (e_machine " +
                             std::to_string(machine) + ", expected 83 = AVR); build it with avr-gcc");
  }
}

}  // namespace

SimulatedMcu::SimulatedMcu(const McuOptions& options) {
  g_log_level = options.simavr_log_level;
  avr_global_logger_set(stderr_logger);
  check_elf_file(options.elf_path);

  elf_firmware_t firmware{};
  if (elf_read_firmware(options.elf_path.c_str(), &firmware) != 0) {
    throw std::runtime_error("simavr could not read '" + options.elf_path +
                             "' as AVR firmware (expected an ELF for an AVR target from avr-gcc)");
  }
  if (firmware.flashsize == 0) {
    throw std::runtime_error("'" + options.elf_path + "' has no code for the AVR flash (.text is empty); "
                             "is it an AVR ELF?");
  }

  mcu_name_ = options.mcu;
  if (firmware.mmcu[0] != '\0') {
    if (mcu_name_ != firmware.mmcu)
      notes_ += "ELF .mmcu section selects MCU '" + std::string(firmware.mmcu) + "' over '" + mcu_name_ + "'. ";
    mcu_name_ = firmware.mmcu;
  }
  f_cpu_hz_ = options.f_cpu_hz;
  if (firmware.frequency != 0) {
    if (f_cpu_hz_ != firmware.frequency)
      notes_ += "ELF .mmcu section selects f_cpu " + std::to_string(firmware.frequency) + " Hz. ";
    f_cpu_hz_ = firmware.frequency;
  }
  if (f_cpu_hz_ == 0) throw std::runtime_error("CPU frequency must be > 0 Hz (got 0; pass --freq HZ)");

  avr_ = avr_make_mcu_by_name(mcu_name_.c_str());
  if (!avr_) {
    throw std::runtime_error("simavr does not know MCU '" + mcu_name_ +
                             "' (expected a simavr core name such as atmega328p; pass --mcu NAME)");
  }
  avr_init(avr_);
  avr_->log = options.simavr_log_level;
  avr_->sleep = no_wall_sleep;
  firmware.frequency = f_cpu_hz_;
  avr_load_firmware(avr_, &firmware);
  avr_->frequency = f_cpu_hz_;
  // avr_load_firmware copied these into the core; the symbol table stays with simavr (its trace
  // code may point into it), which is why main.cpp tells LeakSanitizer to ignore libsimavr.
  std::free(firmware.flash);
  std::free(firmware.eeprom);
  std::free(firmware.fuse);

  // INT0/INT1 sit on PD2/PD3, and PD3 is the base servo pin. In "strict" level-trigger mode
  // (simavr's default) simavr polls a low INTn pin with a cycle timer every single cycle, even
  // when INTn is not enabled, which stops a sleeping CPU from skipping ahead and makes the
  // simulation ~600x slower. The arm firmware uses no external interrupts; a level-triggered
  // INTn would still fire on the low level, just not re-fire every cycle.
  avr_extint_set_strict_lvl_trig(avr_, 0, 0);
  avr_extint_set_strict_lvl_trig(avr_, 1, 0);

  // Keep UART0 quiet on stdout (STDIO echoes firmware text as log lines) and never usleep when
  // the firmware polls UCSRA (POLL_SLEEP); both would break the JSON channel or the pacing.
  for (const char uart : {'0', '1'}) {
    std::uint32_t flags = 0;
    if (avr_ioctl(avr_, AVR_IOCTL_UART_GET_FLAGS(uart), &flags) == 0) {
      flags &= ~static_cast<std::uint32_t>(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
      avr_ioctl(avr_, AVR_IOCTL_UART_SET_FLAGS(uart), &flags);
    }
  }
}

SimulatedMcu::~SimulatedMcu() {
  if (avr_) {
    avr_terminate(avr_);
    std::free(avr_);  // avr_core_allocate() malloc()s the core; simavr has no destroy call
  }
}

SimulatedMcu::State SimulatedMcu::run_until(std::uint64_t cycle_limit) {
  while (avr_->cycle < cycle_limit) {
    const int state = avr_run(avr_);
    if (state == cpu_Done) return State::done;
    if (state == cpu_Crashed) return State::crashed;
  }
  return State::running;
}

std::uint64_t SimulatedMcu::cycle() const { return avr_->cycle; }

double SimulatedMcu::time_s() const { return static_cast<double>(avr_->cycle) / f_cpu_hz_; }

avr_irq_t* SimulatedMcu::port_pin_irq(char port, int pin) const {
  avr_irq_t* irq = avr_io_getirq(avr_, AVR_IOCTL_IOPORT_GETIRQ(port), pin);
  if (!irq) throw std::runtime_error(std::string("MCU ") + mcu_name_ + " has no port " + port);
  return irq;
}

std::span<std::uint8_t> SimulatedMcu::eeprom() const {
  // simavr's EEPROM_SET refuses a full-size image (its bounds check is off by one), but GET with
  // a null buffer hands out the storage itself, which serves both directions.
  avr_eeprom_desc_t desc{nullptr, 0, 0};
  avr_ioctl(avr_, AVR_IOCTL_EEPROM_GET, &desc);
  if (!desc.ee) throw std::runtime_error("MCU " + mcu_name_ + " has no EEPROM");
  return {desc.ee, static_cast<std::size_t>(avr_->e2end) + 1};
}

avr_irq_t* SimulatedMcu::uart_irq(char uart, int which) const {
  avr_irq_t* irq = avr_io_getirq(avr_, AVR_IOCTL_UART_GETIRQ(uart), which);
  if (!irq) throw std::runtime_error(std::string("MCU ") + mcu_name_ + " has no UART" + uart);
  return irq;
}

}  // namespace telearm::avrsim
