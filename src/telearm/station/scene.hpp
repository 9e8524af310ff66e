// The scene document (docs/api.md "Scene document"): keep-out spheres and boxes, a keep-in box,
// plane and line fixtures, keep-out cylinders and triangle meshes (obstacles for the collision
// layer and the planner only: the tool-point fixtures know spheres and boxes), and virtual
// objects the tool can grasp — the thesis's editable model
// of the environment. Saved and loaded as JSON; edited while the station runs (every edit goes
// through the same validation as a loaded file, naming the item and the field).
#pragma once

#include "telearm/motion/coupling.hpp"
#include "telearm/motion/fixtures.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <string>
#include <vector>

namespace telearm::station {

enum class SceneItemKind { keep_out_sphere, keep_out_box, keep_in_box, plane, line, object, keep_out_cylinder, keep_out_mesh };
const char* to_string(SceneItemKind k) noexcept;

/// A solid cylinder: its axis through center_mm along `axis` (unit), length_mm long in all.
struct CylinderItem {
  Eigen::Vector3d center_mm = Eigen::Vector3d::Zero(), axis = Eigen::Vector3d::UnitZ();
  double radius_mm = 0, length_mm = 0;
};
/// A triangle mesh in the base frame (mm); triangles index the vertices.
struct MeshItem {
  std::vector<Eigen::Vector3d> vertices_mm;
  std::vector<std::array<int, 3>> triangles;
};

struct SceneItem {
  std::string id;
  SceneItemKind kind = SceneItemKind::keep_out_sphere;
  motion::Fixture fixture;        // keep-out sphere and box, keep-in box, plane, line
  motion::VirtualObject object;   // kind == object (object.name == id)
  CylinderItem cylinder;          // kind == keep_out_cylinder
  MeshItem mesh;                  // kind == keep_out_mesh
  /// An obstacle only for the collision layer (no motion fixture).
  bool collision_only() const noexcept { return kind == SceneItemKind::keep_out_cylinder || kind == SceneItemKind::keep_out_mesh; }
};

class Scene {
 public:
  /// Bounds on what a scene may hold: every client receives the whole scene on each change, and
  /// numbers beyond these are typing errors or attacks (docs/api.md "Scene").
  static constexpr std::size_t kMaxItems = 256;
  static constexpr double kMaxCoordinate_mm = 10000;  // |x|, |y|, |z| of every point
  static constexpr double kMaxSize_mm = 5000;         // radii, heights, edge lengths
  static constexpr std::size_t kMaxMeshTriangles = 20000;  // all keep-out meshes together
  static constexpr std::size_t kMaxMeshVertices = 20000;

  /// Throws std::invalid_argument naming the item (index or id) and the field for unknown keys,
  /// missing fields, wrong types, non-finite numbers, non-positive sizes, zero normals or
  /// directions, min > max, duplicate ids, coordinates beyond kMaxCoordinate_mm, sizes beyond
  /// kMaxSize_mm, and more than kMaxItems items.
  static Scene from_json(const nlohmann::json& doc, const std::string& source = "scene");
  static Scene load(const std::string& path);  // throws std::runtime_error naming the file
  nlohmann::json to_json() const;
  void save(const std::string& path) const;

  /// Parses one item (`where` names it in messages); an empty id is assigned by add().
  static SceneItem item_from_json(const nlohmann::json& item, const std::string& where);
  static nlohmann::json item_to_json(const SceneItem& item);

  /// Returns the id (a fresh one when the item has none). Throws std::invalid_argument on a
  /// duplicate id and when the scene already holds kMaxItems.
  std::string add(SceneItem item);
  /// Throws std::out_of_range naming the id when it does not exist.
  void update(const std::string& id, SceneItem item);
  void remove(const std::string& id);
  const SceneItem* find(const std::string& id) const noexcept;
  SceneItem* find(const std::string& id) noexcept;

  /// The fixtures the motion applies: keep-outs and the keep-in box always (safety); planes and
  /// lines only when `with_equality_fixtures` (the constrained mode).
  std::vector<motion::Fixture> fixtures(bool with_equality_fixtures) const;

  const std::vector<SceneItem>& items() const noexcept { return items_; }

 private:
  std::vector<SceneItem> items_;
  int next_id_ = 1;
};

}  // namespace telearm::station
