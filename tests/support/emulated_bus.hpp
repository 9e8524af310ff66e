// An in-process BusEmulator (src/telearm/bus/emulator.hpp) served on a pty master: the code
// under test opens the slave `pty` like a USB-serial adapter, so every byte goes through a real
// tty (raw mode). For the bus backend's tests, the Station on bus servos and bench/bench_bus.cpp.
#pragma once

#include "telearm/bus/emulator.hpp"

#include <pty.h>
#include <termios.h>
#include <unistd.h>

#include <array>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>

namespace telearm::testing {

class EmulatedBus {
 public:
  explicit EmulatedBus(bus::EmulatorOptions o) : emulator(std::move(o)) {
    std::array<char, 256> name{};
    int slave = -1;
    if (openpty(&master_, &slave, name.data(), nullptr, nullptr) != 0) throw std::runtime_error("openpty failed");
    termios tio{};
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave, TCSANOW, &tio);
    ::close(slave);
    pty = name.data();
    server_ = std::make_unique<bus::EmulatorServer>(emulator, master_);
  }
  ~EmulatedBus() {
    server_.reset();
    ::close(master_);
  }
  EmulatedBus(const EmulatedBus&) = delete;
  EmulatedBus& operator=(const EmulatedBus&) = delete;

  bus::BusEmulator emulator;
  std::string pty;

 private:
  int master_ = -1;
  std::unique_ptr<bus::EmulatorServer> server_;
};

}  // namespace telearm::testing
