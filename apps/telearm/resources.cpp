// Resource look-up for the installed and the build-tree layouts (resources.hpp).
#include "resources.hpp"

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <set>
#include <vector>

namespace telearm::cli {
namespace {

namespace fs = std::filesystem;

// The variables use_installed_layout() set (reported as "installed", not as the user's choice).
std::set<std::string>& exported() {
  static std::set<std::string> names;
  return names;
}

struct Candidate {
  std::string path, origin;
};

// The first candidate for which `ok` holds; `env` first when set (taken as given, even when it
// is wrong: the user asked for it, and the callers report what is missing there).
template <typename Ok>
ResourcePath first_of(const char* env, const std::vector<Candidate>& candidates, Ok ok) {
  if (const char* v = std::getenv(env); v && *v) return {v, exported().count(env) ? "installed" : std::string("$") + env, v};
  ResourcePath r;
  for (const auto& c : candidates) {
    if (c.path.empty()) continue;
    if (ok(fs::path(c.path))) return {c.path, c.origin, {}};
    r.tried += (r.tried.empty() ? "" : ", ") + c.path;
  }
  if (r.tried.empty()) r.tried = "nothing (no installed layout, no build tree compiled in)";
  return r;
}

bool is_file(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

std::string installed(const std::string& rel) {
  const std::string d = installed_data_dir();
  return d.empty() ? std::string() : d + "/" + rel;
}

#ifndef TELEARM_WEB_DIR_DEFAULT
#define TELEARM_WEB_DIR_DEFAULT ""
#endif
#ifndef TELEARM_MODELS_DIR_DEFAULT
#define TELEARM_MODELS_DIR_DEFAULT ""
#endif
#ifndef TELEARM_FIRMWARE_ELF_DEFAULT
#define TELEARM_FIRMWARE_ELF_DEFAULT ""
#endif
#ifndef TELEARM_AVRSIM_EXE_DEFAULT
#define TELEARM_AVRSIM_EXE_DEFAULT ""
#endif
#ifndef TELEARM_INSTALL_DATA_REL
#define TELEARM_INSTALL_DATA_REL "../share/telearm"
#endif

std::string hex_of(const std::string& elf) {
  if (elf.size() < 4 || elf.compare(elf.size() - 4, 4, ".elf") != 0) return {};
  return elf.substr(0, elf.size() - 4) + ".hex";
}

}  // namespace

std::string self_exe_path() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  return n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
}

std::string installed_data_dir() {
  const std::string self = self_exe_path();
  if (self.empty()) return {};
  std::error_code ec;
  const fs::path d = fs::weakly_canonical(fs::path(self).parent_path() / TELEARM_INSTALL_DATA_REL, ec);
  if (ec || !fs::is_directory(d, ec)) return {};
  return d.string();
}

ResourcePath find_web_dir() {
  return first_of("TELEARM_WEB_DIR", {{installed("web"), "installed"}, {TELEARM_WEB_DIR_DEFAULT, "build tree"}},
                  [](const fs::path& p) { return is_file(p / "index.html"); });
}

ResourcePath find_models_dir() {
  return first_of("TELEARM_MODELS_DIR", {{installed("models"), "installed"}, {TELEARM_MODELS_DIR_DEFAULT, "build tree"}},
                  [](const fs::path& p) { return is_file(p / "so101" / "so101_new_calib.urdf"); });
}

ResourcePath find_firmware_elf() {
  return first_of("TELEARM_FIRMWARE_ELF",
                  {{installed("firmware/telearm_fw.elf"), "installed"}, {TELEARM_FIRMWARE_ELF_DEFAULT, "build tree"}}, is_file);
}

ResourcePath find_firmware_hex() {
  return first_of("TELEARM_FIRMWARE_HEX",
                  {{installed("firmware/telearm_fw.hex"), "installed"}, {hex_of(TELEARM_FIRMWARE_ELF_DEFAULT), "build tree"}}, is_file);
}

ResourcePath find_avrsim_exe() {
  // Installed: next to telearm in bin/ (only when the layout is an installed one, so a build
  // tree's stray copy is never preferred to its own).
  std::string beside;
  if (!installed_data_dir().empty()) beside = (fs::path(self_exe_path()).parent_path() / "telearm-avrsim").string();
  return first_of("TELEARM_AVRSIM", {{beside, "installed"}, {TELEARM_AVRSIM_EXE_DEFAULT, "build tree"}}, is_file);
}

void use_installed_layout() {
  if (installed_data_dir().empty()) return;
  const auto put = [](const char* name, const ResourcePath& r) {
    if (r.origin == "installed" && setenv(name, r.path.c_str(), 0) == 0 && r.path == std::getenv(name)) exported().insert(name);
  };
  put("TELEARM_WEB_DIR", find_web_dir());
  put("TELEARM_MODELS_DIR", find_models_dir());
  put("TELEARM_FIRMWARE_ELF", find_firmware_elf());
  put("TELEARM_FIRMWARE_HEX", find_firmware_hex());
  put("TELEARM_AVRSIM", find_avrsim_exe());
}

}  // namespace telearm::cli
