// pty_link.cpp — create and remove the --pty-link symlink (see the header).
#include "pty_link.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <system_error>
#include <utility>

namespace telearm::avrsim {

PtyLink::PtyLink(std::string link_path, const std::string& pty_path) : path_(std::move(link_path)) {
  if (path_.empty()) return;
  // A previous run that was killed leaves its symlink behind; replace it. Anything else that
  // exists at the path is not ours to remove, and symlink() fails on it.
  std::error_code ec;
  if (std::filesystem::is_symlink(path_, ec)) std::filesystem::remove(path_, ec);
  if (::symlink(pty_path.c_str(), path_.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    const std::string path = std::exchange(path_, {});  // not ours: never unlink it
    throw std::runtime_error("cannot create --pty-link '" + path + "': " + why +
                             " (expected a free path in a writable directory)");
  }
}

PtyLink::~PtyLink() {
  if (!path_.empty()) ::unlink(path_.c_str());
}

}  // namespace telearm::avrsim
