// json_line_writer.cpp — blocking and drop-if-full line writes to stdout (see the header).
#include "json_line_writer.hpp"

#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <climits>

namespace telearm::avrsim {

bool JsonLineWriter::write_required(const std::string& line) { return write_all(line + "\n"); }

void JsonLineWriter::write_report(const std::string& line) {
  pollfd pfd{STDOUT_FILENO, POLLOUT, 0};
  if (line.size() + 1 > PIPE_BUF || poll(&pfd, 1, 0) != 1 || (pfd.revents & POLLOUT) == 0) {
    ++dropped_;
    return;
  }
  write_all(line + "\n");
}

bool JsonLineWriter::write_all(const std::string& text) {
  std::size_t done = 0;
  while (done < text.size() && !broken_) {
    const ssize_t n = ::write(STDOUT_FILENO, text.data() + done, text.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
    } else if (n < 0 && errno != EINTR && errno != EAGAIN) {
      broken_ = true;  // EPIPE: whoever read our reports is gone
    }
  }
  return !broken_;
}

}  // namespace telearm::avrsim
