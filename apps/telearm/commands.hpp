// Registration of the CLI's subcommand groups (one .cpp per group).
#pragma once

#include <CLI/CLI.hpp>

#include <cstdio>
#include <memory>
#include <string>

namespace telearm {
class RobotModel;
struct Calibration;
}
namespace telearm::station {
class Station;
}

namespace telearm::cli {

/// A command's refusal: the message on stderr after "telearm: ", exit status 1.
[[noreturn]] inline void fail(const std::string& message) {
  std::fprintf(stderr, "telearm: %s\n", message.c_str());
  throw CLI::RuntimeError(1);
}

/// `fk` and `ik` (contracts in docs/kinematics.md).
void add_kinematics_commands(CLI::App& app);

/// `sessions`, `export` (recordings).
void add_recording_commands(CLI::App& app);

/// `move` and `link-stats` (apps/telearm/link_commands.cpp, docs/link.md).
void add_link_commands(CLI::App& app);

/// `run`, `script`, `replay` (apps/telearm/station_commands.cpp, docs/api.md).
void add_station_commands(CLI::App& app);

/// The help texts of --model, --base and --tip, the same wherever a model is named.
inline constexpr const char* kModelHelp = "Built-in model name (thesis-5dof, thesis-6dof, so101), model file (.json) or URDF file (.urdf)";
inline constexpr const char* kBaseHelp = "URDF models: the chain's base link (default: the root)";
inline constexpr const char* kTipHelp =
    "URDF models: the chain's tip link (default: the single leaf, or the leaf named like a tool frame: *_frame_link, tool*, tcp*)";

/// The options every command that builds a Station shares.
struct StationCliOptions;
/// --robot when not given: the built-in so101 is a bus-servo arm (six STS3215), so its robot
/// without hardware is the bus emulator; every other model runs on our firmware in simavr.
std::string default_robot(const StationCliOptions& o);
struct StationCliOptions {
  std::string robot;  // empty: default_robot() — avrsim, or bussim for the built-in so101
  std::string model = "thesis-5dof";
  std::string base_link, tip_link;      // URDF chain selection (--base, --tip)
  std::string calibration, scene, db;
  std::string calibration_out;          // where calibration_save writes (see make_station)
  bool use_saved_calibration = false;   // run / calibrate: start from the saved calibration if there is one
  double rate_hz = 100;
  bool no_collision = false;            // --no-collision: no collision geometry (no guard, no planning)
  std::string avrsim_log;
  double avrsim_report_hz = 0;
  // Bus servos (feetech:DEV, dynamixel:DEV, bussim): docs/bus-servos.md.
  unsigned bus_baud = 1'000'000;
  std::string bus_model, bus_ids, bus_centers, bus_dirs, bussim_args;
  // Input devices (docs/input.md): a leader arm and a serial IMU (apps/telearm/input_options.cpp).
  std::string leader, leader_calibration, leader_ids, imu;
  std::string imu_frame, imu_heading;  // "" : zup, heading at engage (docs/input-imu.md "Reference frames")
  unsigned leader_baud = 0;  // 0: the kind's usual (115200 our leader firmware, 1000000 bus servos)
};
/// The leader and IMU options (add_station_options calls it).
void add_input_options(CLI::App* cmd, StationCliOptions& o);
/// The devices those options name, added to the station before it starts (throws
/// std::invalid_argument for a malformed option, naming it).
void add_input_devices(station::Station& station, const StationCliOptions& o);
void add_station_options(CLI::App* cmd, StationCliOptions& o);
std::unique_ptr<station::Station> make_station(const StationCliOptions& o);

/// The calibration in `path` (checked against the model), or Calibration::default_for(model) when empty.
Calibration load_calibration(const std::string& path, const RobotModel& model);

/// $XDG_DATA_HOME/telearm/recordings.sqlite (or under ~/.local/share).
std::string default_recording_path();

/// $XDG_DATA_HOME/telearm/calibration-<model>.json (or under ~/.local/share): where `telearm run`
/// and `telearm calibrate` save a calibration, and load it from when no --calibration is given.
std::string default_calibration_path(const std::string& model_name);

/// `telearm calibrate` (apps/telearm/calibrate_command.cpp).
void add_calibrate_command(CLI::App& app);

/// `ports`, `flash`, `doctor` (apps/telearm/devtools_commands.cpp).
void add_devtools_commands(CLI::App& app);

// api_commands.cpp: api-schema (the message registry as JSON Schema or TypeScript).
void add_api_commands(CLI::App& app);

}  // namespace telearm::cli
