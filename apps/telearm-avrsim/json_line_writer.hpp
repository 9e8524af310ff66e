// json_line_writer.hpp — the simulator's stdout: one JSON object a line, never a stall.
#pragma once

#include <cstdint>
#include <string>

namespace telearm::avrsim {

// Writes whole JSON lines to stdout. Reports must never stall the simulated firmware: when the
// reader falls behind (pipe full) a report is dropped and counted instead of blocking. A pipe
// that polls writable has room for PIPE_BUF bytes, so a shorter line goes in whole.
class JsonLineWriter {
 public:
  // Always written (ready, stop): blocking is right for those.
  bool write_required(const std::string& line);

  // Periodic reports: dropped (and counted) rather than blocking when the reader lags.
  void write_report(const std::string& line);

  [[nodiscard]] std::uint64_t dropped() const { return dropped_; }
  [[nodiscard]] bool broken() const { return broken_; }

 private:
  bool write_all(const std::string& text);
  std::uint64_t dropped_ = 0;
  bool broken_ = false;
};

}  // namespace telearm::avrsim
