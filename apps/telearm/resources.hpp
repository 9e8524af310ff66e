// Where telearm's files are: the built UI, the built-in models, the firmware (ELF for the
// simulator, HEX for flashing) and telearm-avrsim. Two layouts are known:
//   installed (cmake --install, the .deb): PREFIX/bin/telearm and PREFIX/share/telearm/{web,
//             models,firmware}, found relative to the running binary, so any prefix or DESTDIR
//             works and no source tree is needed;
//   build tree: this build's own paths, compiled in (web/dist and models/ of the source tree,
//             build/*/firmware/telearm_fw.elf).
// An environment variable (TELEARM_WEB_DIR, TELEARM_MODELS_DIR, TELEARM_FIRMWARE_ELF,
// TELEARM_FIRMWARE_HEX, TELEARM_AVRSIM) overrides both.
#pragma once

#include <string>

namespace telearm::cli {

/// The resolved path of the running binary (/proc/self/exe), empty if unknown.
std::string self_exe_path();

/// PREFIX/share/telearm when the running binary sits in an installed layout (that directory
/// exists next to it), else empty.
std::string installed_data_dir();

struct ResourcePath {
  std::string path;    // empty: not found
  std::string origin;  // "$TELEARM_WEB_DIR", "installed", "build tree"
  std::string tried;   // what was looked at when not found (for messages)
};

ResourcePath find_web_dir();       // a directory with index.html
ResourcePath find_models_dir();    // a directory with so101/so101_new_calib.urdf
ResourcePath find_firmware_elf();  // telearm_fw.elf
ResourcePath find_firmware_hex();  // telearm_fw.hex
ResourcePath find_avrsim_exe();    // telearm-avrsim

/// For a binary in an installed layout: sets TELEARM_WEB_DIR, TELEARM_MODELS_DIR,
/// TELEARM_FIRMWARE_ELF and TELEARM_AVRSIM (those not already set) to the installed files, so
/// the libraries' own look-ups (built-in models, the avrsim backend) find the prefix's files and
/// never a build tree's. Called first thing in main, before any thread starts.
void use_installed_layout();

}  // namespace telearm::cli
