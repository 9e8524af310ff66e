// pty_link.hpp — an optional stable name (symlink) for the simulator's pty.
//
// The pty path in the ready line is the contract; a per-instance link the user chooses (not a
// fixed one like uart_pty's /tmp/simavr-uart0) is sugar for humans and tools like minicom.
#pragma once

#include <string>

namespace telearm::avrsim {

// A symlink to the pty that lives as long as the simulator. An existing symlink is replaced
// (a previous run that was killed leaves one behind); any other existing file is an error.
class PtyLink {
 public:
  // Empty link_path: no link. Throws std::runtime_error if the link cannot be made.
  PtyLink(std::string link_path, const std::string& pty_path);
  ~PtyLink();
  PtyLink(const PtyLink&) = delete;
  PtyLink& operator=(const PtyLink&) = delete;

 private:
  std::string path_;
};

}  // namespace telearm::avrsim
