// Runs a shell command (the real telearm binary), feeding stdin and capturing stdout, stderr
// and the exit code.
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace telearm::testing {

struct CommandResult {
  int exit_code = -1;
  std::string out, err;
};

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// `env` (e.g. "XDG_DATA_HOME=/tmp/x ") and `cmd` (the whole command line) as given.
inline CommandResult run_command_env(const std::string& env, const std::string& cmd_line, const std::string& stdin_text = "") {
  static int counter = 0;
  const auto dir = std::filesystem::temp_directory_path() / ("telearm_cli_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "in") << stdin_text;
  const std::string cmd = env + cmd_line + " <" + (dir / "in").string() + " >" +
                          (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  CommandResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(dir / "out");
  r.err = slurp(dir / "err");
  std::filesystem::remove_all(dir);
  return r;
}

inline CommandResult run_command(const std::string& args, const std::string& stdin_text = "") {
  return run_command_env("", std::string(TELEARM_CLI) + " " + args, stdin_text);
}

}  // namespace telearm::testing
