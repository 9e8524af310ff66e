// How a URDF's mesh filename names a file: the one reading shared by the station (which serves
// the URDF's directory under /meshes/) and the planning layer (which reads the meshes).
#pragma once

#include <optional>
#include <string>

namespace telearm {

/// The mesh file as a path relative to the URDF's directory, which stands in for every package
/// root: `package://NAME/rest` -> `rest`, a relative path as written. std::nullopt for what is
/// not relative to it: absolute paths, `file://` and other schemes, and a package URL with
/// nothing after the package name.
inline std::optional<std::string> mesh_path_in_urdf_dir(const std::string& filename) {
  std::string rel = filename;
  if (rel.rfind("package://", 0) == 0) {
    const std::size_t slash = rel.find('/', 10);
    if (slash == std::string::npos) return std::nullopt;
    rel = rel.substr(slash + 1);
  } else if (rel.find("://") != std::string::npos) {
    return std::nullopt;
  }
  if (rel.empty() || rel.front() == '/') return std::nullopt;
  return rel;
}

}  // namespace telearm
