// Registration of the CLI's subcommand groups (one .cpp per group).
#pragma once

#include <CLI/CLI.hpp>

namespace telearm::cli {

/// `fk` and `ik` (contracts in DESIGN.md and docs/kinematics.md).
void add_kinematics_commands(CLI::App& app);

/// `sessions`, `export` (recordings).
void add_recording_commands(CLI::App& app);

/// `move` and `link-stats` (apps/telearm/link_commands.cpp, docs/link.md).
void add_link_commands(CLI::App& app);

}  // namespace telearm::cli
