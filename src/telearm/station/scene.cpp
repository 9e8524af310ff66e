#include "telearm/errors.hpp"
#include "telearm/station/scene.hpp"

#include "telearm/kinematics/rotation.hpp"
#include "telearm/station/json_fields.hpp"
#include "telearm/units.hpp"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <stdexcept>

namespace telearm::station {
namespace {

using nlohmann::json;

json vec(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

// Bounded numbers (a keep-out sphere of radius 1e20 mm would stop nothing: its surface is beyond
// every double step; a point 1e300 mm away breaks the distance arithmetic).
Eigen::Vector3d position(JsonFields& r, const std::string& key) {
  const Eigen::Vector3d p = r.vec3(key);
  for (int i = 0; i < 3; ++i)
    if (std::abs(p[i]) > Scene::kMaxCoordinate_mm)
      fail(r.where(), fmt::format("\"{}\"[{}] = {} is outside ±{} mm (the station's workspace bound)", key, i, p[i], Scene::kMaxCoordinate_mm));
  return p;
}

double size(JsonFields& r, const std::string& key) {
  const double v = r.positive(key);
  if (v > Scene::kMaxSize_mm) fail(r.where(), fmt::format("\"{}\" = {} exceeds {} mm", key, v, Scene::kMaxSize_mm));
  return v;
}

// "vertices_mm": [[x, y, z], ...] within the workspace bound, "triangles": [[a, b, c], ...]
// indexing them (each triangle three distinct vertices).
void mesh_from_json(JsonFields& r, MeshItem& mesh) {
  const json& v = r.at("vertices_mm");
  const json& t = r.at("triangles");
  if (!v.is_array() || v.size() < 3 || v.size() > Scene::kMaxMeshVertices)
    fail(r.where(), fmt::format("\"vertices_mm\": expected an array of 3..{} points [x, y, z], got {}", Scene::kMaxMeshVertices,
                                v.is_array() ? fmt::format("{} points", v.size()) : v.type_name()));
  if (!t.is_array() || t.empty() || t.size() > Scene::kMaxMeshTriangles)
    fail(r.where(), fmt::format("\"triangles\": expected an array of 1..{} triangles [a, b, c], got {}", Scene::kMaxMeshTriangles,
                                t.is_array() ? fmt::format("{} triangles", t.size()) : t.type_name()));
  mesh.vertices_mm.clear();
  mesh.triangles.clear();
  for (std::size_t i = 0; i < v.size(); ++i) {
    const json& p = v[i];
    Eigen::Vector3d x;
    bool ok = p.is_array() && p.size() == 3;
    for (int k = 0; ok && k < 3; ++k) {
      ok = p[static_cast<std::size_t>(k)].is_number() && std::isfinite(p[static_cast<std::size_t>(k)].get<double>());
      if (ok) x[k] = p[static_cast<std::size_t>(k)].get<double>();
    }
    if (!ok) fail(r.where(), fmt::format("\"vertices_mm\"[{}]: expected [x, y, z] (three finite numbers, mm), got {}", i, p.dump().substr(0, 60)));
    if (x.cwiseAbs().maxCoeff() > Scene::kMaxCoordinate_mm)
      fail(r.where(), fmt::format("\"vertices_mm\"[{}] is outside ±{} mm (the station's workspace bound)", i, Scene::kMaxCoordinate_mm));
    mesh.vertices_mm.push_back(x);
  }
  const auto n = static_cast<std::int64_t>(v.size());
  for (std::size_t i = 0; i < t.size(); ++i) {
    const json& tri = t[i];
    std::array<int, 3> idx{};
    bool ok = tri.is_array() && tri.size() == 3;
    for (int k = 0; ok && k < 3; ++k) {
      const json& e = tri[static_cast<std::size_t>(k)];
      ok = e.is_number_integer() && e.get<std::int64_t>() >= 0 && e.get<std::int64_t>() < n;
      if (ok) idx[static_cast<std::size_t>(k)] = static_cast<int>(e.get<std::int64_t>());
    }
    if (!ok) fail(r.where(), fmt::format("\"triangles\"[{}]: expected [a, b, c], three vertex indices in 0..{}, got {}", i, n - 1, tri.dump().substr(0, 60)));
    if (idx[0] == idx[1] || idx[1] == idx[2] || idx[0] == idx[2])
      fail(r.where(), fmt::format("\"triangles\"[{}]: expected three different vertices, got [{}, {}, {}]", i, idx[0], idx[1], idx[2]));
    mesh.triangles.push_back(idx);
  }
}

std::size_t mesh_triangles(const std::vector<SceneItem>& items) {
  std::size_t n = 0;
  for (const SceneItem& it : items) n += it.mesh.triangles.size();
  return n;
}
std::size_t mesh_vertices(const std::vector<SceneItem>& items) {
  std::size_t n = 0;
  for (const SceneItem& it : items) n += it.mesh.vertices_mm.size();
  return n;
}

}  // namespace

const char* to_string(SceneItemKind k) noexcept {
  switch (k) {
    case SceneItemKind::keep_out_sphere: return "keep_out_sphere";
    case SceneItemKind::keep_out_box: return "keep_out_box";
    case SceneItemKind::keep_in_box: return "keep_in_box";
    case SceneItemKind::plane: return "plane";
    case SceneItemKind::line: return "line";
    case SceneItemKind::object: return "object";
    case SceneItemKind::keep_out_cylinder: return "keep_out_cylinder";
    case SceneItemKind::keep_out_mesh: return "keep_out_mesh";
  }
  return "?";
}

SceneItem Scene::item_from_json(const json& item, const std::string& where) {
  JsonFields r(item, where);
  SceneItem out;
  if (r.has("id")) {
    out.id = r.string("id");
    if (out.id.empty() || out.id.size() > 64) fail(where, "\"id\": expected 1..64 characters");
  }
  const std::string kind = r.string("kind");
  if (kind == "keep_out_sphere") {
    out.kind = SceneItemKind::keep_out_sphere;
    out.fixture = motion::KeepOutSphere{position(r, "center_mm"), size(r, "radius_mm")};
  } else if (kind == "keep_out_box" || kind == "keep_in_box") {
    Eigen::Vector3d lo, hi;
    r.box(lo, hi);
    for (int i = 0; i < 3; ++i)
      if (std::abs(lo[i]) > kMaxCoordinate_mm || std::abs(hi[i]) > kMaxCoordinate_mm)
        fail(where, fmt::format("\"min_mm\"/\"max_mm\"[{}] = {}/{} is outside ±{} mm", i, lo[i], hi[i], kMaxCoordinate_mm));
    if (kind == "keep_out_box") {
      out.kind = SceneItemKind::keep_out_box;
      out.fixture = motion::KeepOutBox{lo, hi};
    } else {
      out.kind = SceneItemKind::keep_in_box;
      out.fixture = motion::KeepInBox{lo, hi};
    }
  } else if (kind == "plane") {
    out.kind = SceneItemKind::plane;
    out.fixture = motion::PlaneFixture{position(r, "point_mm"), r.unit("normal")};
  } else if (kind == "line") {
    out.kind = SceneItemKind::line;
    out.fixture = motion::LineFixture{position(r, "point_mm"), r.unit("direction")};
  } else if (kind == "object") {
    out.kind = SceneItemKind::object;
    motion::VirtualObject& o = out.object;
    const std::string shape = r.string("shape");
    if (shape == "box") {
      o.shape = motion::ObjectShape::box;
      o.size_mm = r.vec3("size_mm");
      if (!(o.size_mm.minCoeff() > 0 && o.size_mm.maxCoeff() <= kMaxSize_mm))
        fail(where, fmt::format("\"size_mm\": expected three edge lengths in (0, {}] mm, got [{}, {}, {}]", kMaxSize_mm, o.size_mm.x(), o.size_mm.y(), o.size_mm.z()));
    } else if (shape == "sphere") {
      o.shape = motion::ObjectShape::sphere;
      o.size_mm = Eigen::Vector3d::Constant(size(r, "radius_mm"));
    } else if (shape == "cylinder") {
      o.shape = motion::ObjectShape::cylinder;
      const double radius = size(r, "radius_mm");
      o.size_mm = Eigen::Vector3d(radius, radius, size(r, "height_mm"));
    } else {
      fail(where, fmt::format("\"shape\": expected box, sphere or cylinder, got \"{}\"", shape));
    }
    const Eigen::Vector3d zyx = r.vec3("zyx_deg");
    if (zyx.cwiseAbs().maxCoeff() > 360) fail(where, fmt::format("\"zyx_deg\": expected angles within ±360 deg, got [{}, {}, {}]", zyx[0], zyx[1], zyx[2]));
    o.T_base_object = Eigen::Isometry3d::Identity();
    o.T_base_object.linear() = rotation_from_zyx({zyx[0] * kDeg, zyx[1] * kDeg, zyx[2] * kDeg});
    o.T_base_object.translation() = position(r, "position_mm");
  } else if (kind == "keep_out_cylinder") {
    out.kind = SceneItemKind::keep_out_cylinder;
    out.cylinder.center_mm = position(r, "center_mm");
    out.cylinder.axis = r.has("axis") ? r.unit("axis") : Eigen::Vector3d::UnitZ();
    out.cylinder.radius_mm = size(r, "radius_mm");
    out.cylinder.length_mm = size(r, "length_mm");
  } else if (kind == "keep_out_mesh") {
    out.kind = SceneItemKind::keep_out_mesh;
    mesh_from_json(r, out.mesh);
  } else {
    fail(where, fmt::format("\"kind\": expected keep_out_sphere, keep_out_box, keep_in_box, keep_out_cylinder, keep_out_mesh, plane, line or object, got \"{}\"", kind));
  }
  r.finish();
  if (out.kind != SceneItemKind::object && !out.collision_only()) motion::validate(out.fixture);
  return out;
}

json Scene::item_to_json(const SceneItem& item) {
  json j = {{"id", item.id}, {"kind", to_string(item.kind)}};
  switch (item.kind) {
    case SceneItemKind::keep_out_sphere: {
      const auto& s = std::get<motion::KeepOutSphere>(item.fixture);
      j["center_mm"] = vec(s.center);
      j["radius_mm"] = s.radius;
      break;
    }
    case SceneItemKind::keep_out_box: {
      const auto& b = std::get<motion::KeepOutBox>(item.fixture);
      j["min_mm"] = vec(b.min);
      j["max_mm"] = vec(b.max);
      break;
    }
    case SceneItemKind::keep_in_box: {
      const auto& b = std::get<motion::KeepInBox>(item.fixture);
      j["min_mm"] = vec(b.min);
      j["max_mm"] = vec(b.max);
      break;
    }
    case SceneItemKind::plane: {
      const auto& p = std::get<motion::PlaneFixture>(item.fixture);
      j["point_mm"] = vec(p.point);
      j["normal"] = vec(p.normal);
      break;
    }
    case SceneItemKind::line: {
      const auto& l = std::get<motion::LineFixture>(item.fixture);
      j["point_mm"] = vec(l.point);
      j["direction"] = vec(l.direction);
      break;
    }
    case SceneItemKind::keep_out_cylinder:
      j["center_mm"] = vec(item.cylinder.center_mm);
      j["axis"] = vec(item.cylinder.axis);
      j["radius_mm"] = item.cylinder.radius_mm;
      j["length_mm"] = item.cylinder.length_mm;
      break;
    case SceneItemKind::keep_out_mesh: {
      json v = json::array(), t = json::array();
      for (const Eigen::Vector3d& p : item.mesh.vertices_mm) v.push_back(vec(p));
      for (const auto& tri : item.mesh.triangles) t.push_back(json::array({tri[0], tri[1], tri[2]}));
      j["vertices_mm"] = std::move(v);
      j["triangles"] = std::move(t);
      break;
    }
    case SceneItemKind::object: {
      const motion::VirtualObject& o = item.object;
      switch (o.shape) {
        case motion::ObjectShape::box:
          j["shape"] = "box";
          j["size_mm"] = vec(o.size_mm);
          break;
        case motion::ObjectShape::sphere:
          j["shape"] = "sphere";
          j["radius_mm"] = o.size_mm.x();
          break;
        case motion::ObjectShape::cylinder:
          j["shape"] = "cylinder";
          j["radius_mm"] = o.size_mm.x();
          j["height_mm"] = o.size_mm.z();
          break;
      }
      const ZyxAngles a = zyx_from_rotation(o.T_base_object.linear());
      j["position_mm"] = vec(o.T_base_object.translation());
      j["zyx_deg"] = json::array({a.yaw_rad / kDeg, a.pitch_rad / kDeg, a.roll_rad / kDeg});
      break;
    }
  }
  return j;
}

Scene Scene::from_json(const json& doc, const std::string& source) {
  if (!doc.is_object()) fail(source, fmt::format("expected an object {{\"version\":1,\"items\":[...]}}, got {}", doc.type_name()));
  for (const auto& [key, value] : doc.items())
    if (key != "version" && key != "items") fail(source, fmt::format("unknown field \"{}\" (expected version, items)", key));
  if (!doc.contains("version") || doc["version"] != 1) fail(source, "\"version\": expected 1");
  if (!doc.contains("items") || !doc["items"].is_array()) fail(source, "\"items\": expected an array");
  Scene scene;
  const json& items = doc["items"];
  if (items.size() > kMaxItems) fail(source, fmt::format("\"items\": at most {} items, got {}", kMaxItems, items.size()));
  for (size_t i = 0; i < items.size(); ++i) {
    std::string where = fmt::format("{}: items[{}]", source, i);
    if (items[i].is_object() && items[i].contains("id") && items[i]["id"].is_string()) where += fmt::format(" (\"{}\")", items[i]["id"].get<std::string>());
    SceneItem item = item_from_json(items[i], where);
    if (!item.id.empty() && scene.find(item.id)) fail(where, fmt::format("duplicate id \"{}\"", item.id));
    scene.add(std::move(item));
  }
  return scene;
}

Scene Scene::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(fmt::format("cannot open scene file '{}'", path));
  json doc;
  try {
    doc = json::parse(in);
  } catch (const json::parse_error& e) {
    throw std::runtime_error(fmt::format("scene file '{}' is not valid JSON: {}", path, e.what()));
  }
  try {
    return from_json(doc, path);
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(e.what());
  }
}

json Scene::to_json() const {
  json items = json::array();
  for (const SceneItem& it : items_) items.push_back(item_to_json(it));
  return {{"version", 1}, {"items", items}};
}

void Scene::save(const std::string& path) const {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(fmt::format("cannot write scene file '{}'", path));
  out << to_json().dump(2) << '\n';
  if (!out) throw std::runtime_error(fmt::format("writing scene file '{}' failed", path));
}

std::string Scene::add(SceneItem item) {
  if (items_.size() >= kMaxItems)
    throw std::invalid_argument(fmt::format("scene: full ({} items, the limit); remove some first", kMaxItems));
  if (mesh_triangles(items_) + item.mesh.triangles.size() > kMaxMeshTriangles ||
      mesh_vertices(items_) + item.mesh.vertices_mm.size() > kMaxMeshVertices)
    throw std::invalid_argument(fmt::format("scene: keep-out meshes hold at most {} triangles and {} vertices together; this one would make {} and {}",
                                            kMaxMeshTriangles, kMaxMeshVertices, mesh_triangles(items_) + item.mesh.triangles.size(),
                                            mesh_vertices(items_) + item.mesh.vertices_mm.size()));
  if (item.id.empty()) {
    do {
      item.id = fmt::format("{}{}", item.kind == SceneItemKind::object ? "object" : "item", next_id_++);
    } while (find(item.id));
  } else if (find(item.id)) {
    throw std::invalid_argument(fmt::format("scene: an item with id \"{}\" already exists", item.id));
  }
  if (item.kind == SceneItemKind::object) item.object.name = item.id;
  items_.push_back(std::move(item));
  return items_.back().id;
}

void Scene::update(const std::string& id, SceneItem item) {
  SceneItem* existing = find(id);
  if (!existing) throw std::out_of_range(fmt::format("scene: no item with id \"{}\"", id));
  if (mesh_triangles(items_) - existing->mesh.triangles.size() + item.mesh.triangles.size() > kMaxMeshTriangles ||
      mesh_vertices(items_) - existing->mesh.vertices_mm.size() + item.mesh.vertices_mm.size() > kMaxMeshVertices)
    throw std::invalid_argument(fmt::format("scene: keep-out meshes hold at most {} triangles and {} vertices together", kMaxMeshTriangles, kMaxMeshVertices));
  item.id = id;
  if (item.kind == SceneItemKind::object) item.object.name = id;
  *existing = std::move(item);
}

void Scene::remove(const std::string& id) {
  for (auto it = items_.begin(); it != items_.end(); ++it)
    if (it->id == id) {
      items_.erase(it);
      return;
    }
  throw std::out_of_range(fmt::format("scene: no item with id \"{}\"", id));
}

const SceneItem* Scene::find(const std::string& id) const noexcept {
  for (const SceneItem& it : items_)
    if (it.id == id) return &it;
  return nullptr;
}
SceneItem* Scene::find(const std::string& id) noexcept {
  for (SceneItem& it : items_)
    if (it.id == id) return &it;
  return nullptr;
}

std::vector<motion::Fixture> Scene::fixtures(bool with_equality_fixtures) const {
  std::vector<motion::Fixture> out;
  for (const SceneItem& it : items_) {
    const bool equality = it.kind == SceneItemKind::plane || it.kind == SceneItemKind::line;
    if (it.kind == SceneItemKind::object || it.collision_only() || (equality && !with_equality_fixtures)) continue;
    out.push_back(it.fixture);
  }
  return out;
}

}  // namespace telearm::station
