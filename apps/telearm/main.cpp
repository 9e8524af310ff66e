// telearm: command-line entry. Subcommands live in *_commands.cpp; errors in user input are
// reported as "telearm: error: ..." with exit code 2, never as a crash.
#include "commands.hpp"
#include "resources.hpp"

#include <cstdio>
#include <exception>

int main(int argc, char** argv) {
  // An installed telearm (PREFIX/bin) uses PREFIX/share/telearm, never a build tree's files.
  telearm::cli::use_installed_layout();
  CLI::App app{"telearm: supervisory teleoperation station for low-cost serial robot arms"};
  app.set_version_flag("--version", "telearm " TELEARM_VERSION);
  app.require_subcommand(1);
  telearm::cli::add_kinematics_commands(app);
  telearm::cli::add_recording_commands(app);
  telearm::cli::add_link_commands(app);
  telearm::cli::add_station_commands(app);
  telearm::cli::add_calibrate_command(app);
  telearm::cli::add_api_commands(app);
  telearm::cli::add_devtools_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "telearm: error: %s\n", e.what());
    return 2;
  }
  return 0;
}
