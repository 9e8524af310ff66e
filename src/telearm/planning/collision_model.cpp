// The arm's collision geometry and its allowed-collision matrix (see collision_model.hpp).
#include "telearm/planning/collision_model.hpp"

#include "telearm/model/mesh_reference.hpp"
#include "telearm/planning/live_geometry.hpp"
#include "telearm/motion/teleop_servo.hpp"

#include <fcl/geometry/bvh/BVH_model.h>
#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/cylinder.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/math/bv/OBBRSS.h>
#include <fcl/narrowphase/collision.h>

#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>
#include <stdexcept>
#include <unordered_map>
#include <unordered_set>

#include <fmt/format.h>

namespace telearm::planning {
namespace {

using Geometry = fcl::CollisionGeometry<double>;

// FNV-1a over the bytes of everything that decides the geometry and the ACM.
struct Hasher {
  std::uint64_t h = 1469598103934665603ull;
  void bytes(const void* p, size_t n) {
    const auto* c = static_cast<const unsigned char*>(p);
    for (size_t i = 0; i < n; ++i) h = (h ^ c[i]) * 1099511628211ull;
  }
  void num(double v) { bytes(&v, sizeof v); }
  void num(std::int64_t v) { bytes(&v, sizeof v); }
  void str(const std::string& s) {
    num(static_cast<std::int64_t>(s.size()));
    bytes(s.data(), s.size());
  }
  void iso(const Eigen::Isometry3d& T) {
    for (int i = 0; i < 12; ++i) num(T.matrix()(i % 3, i / 3));
  }
};

std::shared_ptr<Geometry> with_aabb(std::shared_ptr<Geometry> g) {
  g->computeLocalAABB();
  return g;
}

CollisionBody primitive_body(const Shape& s, const std::string& where) {
  auto positive = [&](double v, const char* field) {
    if (!std::isfinite(v) || !(v > 0))
      throw std::invalid_argument(fmt::format("{}: collision {} must be a finite number > 0 mm, got {}", where, field, v));
  };
  CollisionBody b;
  b.T_link_body = s.T_link_shape;
  switch (s.kind) {
    case ShapeKind::box:
      for (int i = 0; i < 3; ++i) positive(s.box_size_mm[i], "box size");
      b.kind = BodyKind::box;
      b.geometry = with_aabb(std::make_shared<fcl::Boxd>(s.box_size_mm.x(), s.box_size_mm.y(), s.box_size_mm.z()));
      break;
    case ShapeKind::cylinder:
      positive(s.radius_mm, "cylinder radius");
      positive(s.length_mm, "cylinder length");
      b.kind = BodyKind::cylinder;
      b.geometry = with_aabb(std::make_shared<fcl::Cylinderd>(s.radius_mm, s.length_mm));
      break;
    case ShapeKind::sphere:
      positive(s.radius_mm, "sphere radius");
      b.kind = BodyKind::sphere;
      b.geometry = with_aabb(std::make_shared<fcl::Sphered>(s.radius_mm));
      break;
    case ShapeKind::mesh: break;  // not here
  }
  return b;
}

int moving_rows_before(const RobotModel& m, int rows) {
  int n = 0;
  for (int i = 0; i < rows; ++i) n += m.joints()[static_cast<size_t>(i)].type != JointType::fixed;
  return n;
}

void hash_body(Hasher& h, const CollisionBody& b) {
  h.num(static_cast<std::int64_t>(b.kind));
  h.iso(b.T_link_body);
  h.num(b.bound_radius_mm);
  h.bytes(b.bound_center_mm.data(), 3 * sizeof(double));
}

// The ACMs computed so far in this process, by CollisionModel::key().
std::mutex acm_cache_mutex;
std::unordered_map<std::uint64_t, AllowedCollisionMatrix>& acm_cache() {
  static std::unordered_map<std::uint64_t, AllowedCollisionMatrix> cache;
  return cache;
}

// A mesh file as FCL geometry in mm. Read once per process and (file, scale, size, mtime): the
// SO-101's 17 meshes (~400k triangles) take seconds to read and build, and every station start,
// test and planner rebuild would pay that again.
struct MeshGeometry {
  std::shared_ptr<const Geometry> geometry;
  int triangles = 0;
  std::uint64_t content_hash = 0;  // of the vertices (mm) and triangles, for CollisionModel::key
  std::shared_ptr<const Geometry> coarse;  // vertex-clustered (kCoarseCell_mm), for the FCL live path
  int coarse_triangles = 0;
  std::shared_ptr<const live::SphereTree> spheres;  // the surface's sphere cover, for live queries
};

// The live queries' meshes: every vertex moved to the centre of its kCoarseCell_mm grid cell,
// the triangles that fell together merged (vertex clustering). Every triangle keeps its corners'
// images, so every point of the true surface lies within half a cell diagonal of the coarse
// surface (barycentric images move no farther than the corners): a distance to the coarse mesh
// minus that bound never exceeds the true distance. Triangles that collapsed to a point or a
// segment (two corners in one cell, or three cells in a row) are dropped (FCL's triangle routines
// return garbage for them); their images are
// corners and edges of the neighbours they share vertices with, so the bound holds for a
// connected surface.
constexpr double kCoarseCell_mm = 3.0;
const double kCoarseError_mm = kCoarseCell_mm * std::sqrt(3.0) / 2;
std::shared_ptr<const Geometry> clustered(const std::vector<fcl::Vector3d>& ps, const std::vector<fcl::Triangle>& ts, int& triangles_out) {
  std::unordered_map<std::int64_t, int> cell_index;
  std::vector<fcl::Vector3d> cps;
  std::vector<int> remap(ps.size());
  for (size_t i = 0; i < ps.size(); ++i) {
    const Eigen::Vector3d c = (ps[i] / kCoarseCell_mm).array().floor();
    const std::int64_t key = ((static_cast<std::int64_t>(c.x()) + (1 << 20)) << 42) ^ ((static_cast<std::int64_t>(c.y()) + (1 << 20)) << 21) ^
                             (static_cast<std::int64_t>(c.z()) + (1 << 20));
    auto [it, fresh] = cell_index.emplace(key, static_cast<int>(cps.size()));
    if (fresh) cps.emplace_back((c.array() + 0.5) * kCoarseCell_mm);
    remap[i] = it->second;
  }
  std::unordered_set<std::int64_t> seen;
  std::vector<fcl::Triangle> cts;
  for (const fcl::Triangle& t : ts) {
    std::array<std::int64_t, 3> v = {remap[t[0]], remap[t[1]], remap[t[2]]};
    std::sort(v.begin(), v.end());
    if (v[0] == v[1] || v[1] == v[2]) continue;  // collapsed to a segment or a point
    // Three cell centres in a row: no area either (FCL's GJK answers nonsense for those).
    if ((cps[static_cast<size_t>(v[1])] - cps[static_cast<size_t>(v[0])]).cross(cps[static_cast<size_t>(v[2])] - cps[static_cast<size_t>(v[0])]).norm() <
        1e-6 * kCoarseCell_mm * kCoarseCell_mm)
      continue;
    const std::int64_t key = (v[0] << 42) ^ (v[1] << 21) ^ v[2];
    if (!seen.insert(key).second) continue;
    cts.emplace_back(static_cast<size_t>(v[0]), static_cast<size_t>(v[1]), static_cast<size_t>(v[2]));
  }
  auto bvh = std::make_shared<fcl::BVHModel<fcl::OBBRSSd>>();
  bvh->beginModel(static_cast<int>(cts.size()), static_cast<int>(cps.size()));
  bvh->addSubModel(cps, cts);
  bvh->endModel();
  bvh->computeLocalAABB();
  triangles_out = static_cast<int>(cts.size());
  return bvh;
}
std::mutex mesh_cache_mutex;
MeshGeometry cached_mesh(const std::string& path, const Eigen::Vector3d& scale) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  const auto mtime = ec ? std::filesystem::file_time_type{} : std::filesystem::last_write_time(path, ec);
  const std::string key = fmt::format("{}|{}|{}|{}|{}|{}", path, scale.x(), scale.y(), scale.z(), ec ? 0 : size,
                                      static_cast<long long>(mtime.time_since_epoch().count()));
  static std::unordered_map<std::string, MeshGeometry> cache;
  {
    std::lock_guard lock(mesh_cache_mutex);
    if (auto it = cache.find(key); it != cache.end()) return it->second;
  }
  const LoadedMesh mesh = load_mesh(path);
  // URDF mesh files are in metres (REP 103), scaled per axis: mm here.
  std::vector<fcl::Vector3d> ps;
  ps.reserve(mesh.vertices.size());
  for (const Eigen::Vector3d& v : mesh.vertices) ps.emplace_back(1000.0 * v.cwiseProduct(scale));
  std::vector<fcl::Triangle> ts;
  ts.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) ts.emplace_back(static_cast<size_t>(t[0]), static_cast<size_t>(t[1]), static_cast<size_t>(t[2]));
  Hasher h;
  h.bytes(ps.data(), ps.size() * sizeof(fcl::Vector3d));
  for (const auto& t : mesh.triangles) h.bytes(t.data(), sizeof t);
  auto bvh = std::make_shared<fcl::BVHModel<fcl::OBBRSSd>>();
  bvh->beginModel(static_cast<int>(ts.size()), static_cast<int>(ps.size()));
  bvh->addSubModel(ps, ts);
  bvh->endModel();
  bvh->computeLocalAABB();
  MeshGeometry out{bvh, static_cast<int>(ts.size()), h.h, nullptr, 0, nullptr};
  out.coarse = clustered(ps, ts, out.coarse_triangles);
  {
    std::vector<Eigen::Vector3d> vs(ps.begin(), ps.end());
    out.spheres = std::make_shared<const live::SphereTree>(vs, mesh.triangles, kLiveSphereCell_mm);
  }
  std::lock_guard lock(mesh_cache_mutex);
  cache.emplace(key, out);
  return out;
}

}  // namespace

const char* to_string(BodyKind k) noexcept {
  switch (k) {
    case BodyKind::box: return "box";
    case BodyKind::cylinder: return "cylinder";
    case BodyKind::sphere: return "sphere";
    case BodyKind::mesh: return "mesh";
    case BodyKind::capsule: return "capsule";
  }
  return "?";
}

const char* to_string(PairRule r) noexcept {
  switch (r) {
    case PairRule::checked: return "checked";
    case PairRule::same_link: return "same_link";
    case PairRule::adjacent: return "adjacent";
    case PairRule::never_touched: return "never_touched";
    case PairRule::always_touched: return "always_touched";
  }
  return "?";
}

std::string resolve_mesh_path(const std::string& mesh_path, const std::string& mesh_dir) {
  if (mesh_path.rfind("file://", 0) == 0) return mesh_path.substr(7);
  const std::optional<std::string> rel = mesh_path_in_urdf_dir(mesh_path);
  if (!rel) return mesh_path;  // absolute, or nothing we can resolve: read (or fail) as written
  return mesh_dir.empty() ? *rel : mesh_dir + "/" + *rel;
}

LoadedMesh load_mesh(const std::string& path) {
  Assimp::Importer importer;
  const aiScene* scene = importer.ReadFile(path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType);
  if (!scene || !scene->mRootNode)
    throw std::invalid_argument(fmt::format("mesh '{}' could not be read: {}", path, importer.GetErrorString()));
  LoadedMesh out;
  // Every node's meshes with the node's accumulated transform (DAE files nest them; STL has one).
  struct Item {
    const aiNode* node;
    aiMatrix4x4 T;
  };
  std::vector<Item> stack{{scene->mRootNode, scene->mRootNode->mTransformation}};
  while (!stack.empty()) {
    const Item it = stack.back();
    stack.pop_back();
    for (unsigned k = 0; k < it.node->mNumMeshes; ++k) {
      const aiMesh* mesh = scene->mMeshes[it.node->mMeshes[k]];
      const int base = static_cast<int>(out.vertices.size());
      for (unsigned v = 0; v < mesh->mNumVertices; ++v) {
        const aiVector3D p = it.T * mesh->mVertices[v];
        out.vertices.emplace_back(p.x, p.y, p.z);
      }
      for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
        const aiFace& face = mesh->mFaces[f];
        // Points, lines and triangles with a repeated corner carry no surface. (assimp reads a
        // coordinate that is not a number as 0 or joins a NaN corner onto another vertex: such a
        // face comes out with a repeated index.)
        if (face.mNumIndices != 3 || face.mIndices[0] == face.mIndices[1] || face.mIndices[1] == face.mIndices[2] ||
            face.mIndices[0] == face.mIndices[2])
          continue;
        out.triangles.push_back({base + static_cast<int>(face.mIndices[0]), base + static_cast<int>(face.mIndices[1]),
                                 base + static_cast<int>(face.mIndices[2])});
      }
    }
    for (unsigned c = 0; c < it.node->mNumChildren; ++c)
      stack.push_back({it.node->mChildren[c], it.T * it.node->mChildren[c]->mTransformation});
  }
  if (out.triangles.empty()) throw std::invalid_argument(fmt::format("mesh '{}' has no triangles", path));
  return out;
}

int CollisionModel::bodies() const noexcept {
  int n = 0;
  for (const CollisionLink& l : links_) n += static_cast<int>(l.bodies.size());
  return n;
}

std::shared_ptr<const CollisionModel> CollisionModel::build(const RobotModel& robot, const CollisionModelOptions& options) {
  return std::shared_ptr<const CollisionModel>(new CollisionModel(robot, options));
}

CollisionModel::CollisionModel(const RobotModel& robot, const CollisionModelOptions& options) : robot_(robot), options_(options) {
  if (!(options.link_radius_mm > 0) || !std::isfinite(options.link_radius_mm))
    throw std::invalid_argument(fmt::format("collision model: link_radius_mm must be a finite number > 0, got {}", options.link_radius_mm));
  if (options.acm_samples < 1)
    throw std::invalid_argument(fmt::format("collision model: acm_samples must be >= 1, got {}", options.acm_samples));
  Hasher h;
  for (const Joint& j : robot.joints()) {
    h.num(static_cast<std::int64_t>(j.type));
    h.iso(j.T_before);
    h.iso(j.T_after);
    h.num(j.offset);
    h.num(j.fixed_value);
    h.num(j.min);
    h.num(j.max);
  }
  h.iso(robot.T_flange_tool());
  if (const auto& g = robot.gripper()) {
    h.num(static_cast<std::int64_t>(g->frame));
    h.num(static_cast<std::int64_t>(g->type));
    h.iso(g->T_frame_joint);
    h.iso(g->T_after);
    h.num(g->min);
    h.num(g->max);
  }
  h.num(options.link_radius_mm);
  h.num(static_cast<std::int64_t>(options.acm_samples));
  h.num(static_cast<std::int64_t>(options.acm_seed));

  capsules_ = std::none_of(robot.link_geometry().begin(), robot.link_geometry().end(),
                           [](const LinkGeometry& g) { return !g.collisions.empty(); });
  const int rows = static_cast<int>(robot.joints().size());
  if (capsules_) {
    // The engine's capsules (motion::link_segment), zero-length segments skipped.
    FkWorkspace fk(robot);
    const Eigen::VectorXd home = robot.home();
    forward_kinematics(robot, as_span(home), fk);
    for (std::size_t frame = motion::link_segment_first(); frame < motion::link_segment_end(fk); ++frame) {
      const int i = static_cast<int>(frame);
      const bool to_tool = i == rows;
      const auto [a, b] = motion::link_segment(fk, frame);
      const double length = (b - a).norm();
      if (length < 1e-9) continue;
      CollisionLink l;
      l.name = to_tool ? "tool" : robot.joints()[frame].name;
      l.placement = LinkPlacement::segment;
      l.frame = i;
      l.capsule_radius_mm = options.link_radius_mm;
      l.capsule_length_mm = length;
      l.depth = moving_rows_before(robot, to_tool ? rows : i + 1);
      CollisionBody body;
      body.kind = BodyKind::capsule;
      body.geometry = with_aabb(std::make_shared<fcl::Capsuled>(options.link_radius_mm, length));
      body.bound_radius_mm = length / 2 + options.link_radius_mm;
      l.bodies.push_back(body);
      links_.push_back(std::move(l));
    }
    // A capsule is a rigid segment: its length must not depend on q.
    std::mt19937_64 rng(options.acm_seed);
    Eigen::VectorXd q(robot.dof());
    for (int k = 0; k < 20; ++k) {
      for (int j = 0; j < robot.dof(); ++j)
        q[j] = std::uniform_real_distribution<double>(robot.actuated_joint(j).min, robot.actuated_joint(j).max)(rng);
      forward_kinematics(robot, as_span(q), fk);
      for (const CollisionLink& l : links_) {
        const auto [a, b] = motion::link_segment(fk, static_cast<size_t>(l.frame));
        if (std::abs((b - a).norm() - l.capsule_length_mm) > 1e-6)
          throw std::invalid_argument(fmt::format(
              "collision model '{}': the capsule of '{}' changes length with q ({} mm at home, {} mm elsewhere; a prismatic joint?): "
              "give the model collision shapes instead", robot.name(), l.name, l.capsule_length_mm, (b - a).norm()));
      }
    }
  } else {
    // Meshes are read once per (resolved file, scale) and shared by the links that use them.
    std::map<std::string, MeshGeometry> meshes;
    for (const LinkGeometry& g : robot.link_geometry()) {
      if (g.collisions.empty()) continue;
      CollisionLink l;
      l.name = g.link_name;
      l.placement = g.on_jaw ? LinkPlacement::jaw : LinkPlacement::frame;
      l.frame = g.frame;
      l.T_frame_link = g.T_frame_link;
      l.depth = moving_rows_before(robot, g.frame) + (g.on_jaw ? 1 : 0);
      for (size_t s = 0; s < g.collisions.size(); ++s) {
        const Shape& shape = g.collisions[s];
        const std::string where = fmt::format("link '{}' collision {}", g.link_name, s);
        if (shape.kind != ShapeKind::mesh) {
          l.bodies.push_back(primitive_body(shape, where));
        } else {
          for (int i = 0; i < 3; ++i)
            if (!(shape.mesh_scale[i] > 0) || !std::isfinite(shape.mesh_scale[i]))
              throw std::invalid_argument(fmt::format("{}: mesh scale must be finite and > 0, got {}", where, shape.mesh_scale[i]));
          const std::string path = resolve_mesh_path(shape.mesh_path, options.mesh_dir.empty() ? robot.mesh_dir() : options.mesh_dir);
          const std::string key = fmt::format("{}|{}|{}|{}", path, shape.mesh_scale.x(), shape.mesh_scale.y(), shape.mesh_scale.z());
          auto it = meshes.find(key);
          if (it == meshes.end()) {
            try {
              it = meshes.emplace(key, cached_mesh(path, shape.mesh_scale)).first;
            } catch (const std::invalid_argument& e) {
              throw std::invalid_argument(fmt::format("{} ('{}'): {}", where, shape.mesh_path, e.what()));
            }
            h.num(static_cast<std::int64_t>(it->second.content_hash));
          }
          CollisionBody b;
          b.kind = BodyKind::mesh;
          b.geometry = it->second.geometry;
          b.coarse = it->second.coarse;
          b.coarse_error_mm = kCoarseError_mm;
          b.coarse_triangles = it->second.coarse_triangles;
          b.spheres = it->second.spheres;
          b.T_link_body = shape.T_link_shape;
          b.source = path;
          b.triangles = it->second.triangles;
          l.bodies.push_back(b);
        }
      }
      links_.push_back(std::move(l));
    }
  }
  for (CollisionLink& l : links_) {
    h.str(l.name);
    h.num(static_cast<std::int64_t>(l.placement));
    h.num(static_cast<std::int64_t>(l.frame));
    h.iso(l.T_frame_link);
    for (CollisionBody& b : l.bodies) {
      if (b.kind != BodyKind::capsule) {
        b.bound_center_mm = b.geometry->aabb_center;
        b.bound_radius_mm = b.geometry->aabb_radius;
      }
      hash_body(h, b);
    }
  }
  key_ = h.h;

  const int n = static_cast<int>(links_.size());
  {
    std::lock_guard lock(acm_cache_mutex);
    if (auto it = acm_cache().find(key_); it != acm_cache().end()) acm_ = it->second;
  }
  if (acm_.size() != n) {
    compute_acm();
    std::lock_guard lock(acm_cache_mutex);
    acm_cache().emplace(key_, acm_);
  }
  for (int a = 0; a < n; ++a)
    for (int b = a + 1; b < n; ++b)
      if (!acm_.allowed(a, b)) self_pairs_.emplace_back(a, b);
}

void CollisionModel::body_poses(const FkWorkspace& fk, double gripper_value, std::span<Eigen::Isometry3d> out) const noexcept {
  size_t k = 0;
  for (const CollisionLink& l : links_) {
    if (l.placement == LinkPlacement::segment) {
      const auto [a, b] = motion::link_segment(fk, static_cast<size_t>(l.frame));
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), b - a).toRotationMatrix();
      T.translation() = (a + b) / 2;
      for (size_t i = 0; i < l.bodies.size(); ++i) out[k++] = T;
      continue;
    }
    Eigen::Isometry3d T_link = fk.T_base_link[static_cast<size_t>(l.frame)];
    if (l.placement == LinkPlacement::jaw && robot_.gripper()) T_link = T_link * robot_.gripper()->T_frame_jaw(gripper_value);
    T_link = T_link * l.T_frame_link;
    for (const CollisionBody& b : l.bodies) out[k++] = T_link * b.T_link_body;
  }
}

void CollisionModel::compute_acm() {
  const auto t0 = std::chrono::steady_clock::now();
  const int n = static_cast<int>(links_.size());
  acm_ = AllowedCollisionMatrix(n);
  // Adjacent: neighbours along the chain among the links that have geometry (two links with
  // only geometry-less links between them meet at a joint just the same).
  std::vector<int> depths;
  for (const CollisionLink& l : links_) depths.push_back(l.depth);
  std::sort(depths.begin(), depths.end());
  depths.erase(std::unique(depths.begin(), depths.end()), depths.end());
  auto rank = [&](int depth) { return static_cast<int>(std::lower_bound(depths.begin(), depths.end(), depth) - depths.begin()); };
  std::vector<std::pair<int, int>> swept;
  for (int a = 0; a < n; ++a) {
    acm_.set(a, a, PairRule::same_link);
    for (int b = a + 1; b < n; ++b) {
      if (std::abs(rank(links_[static_cast<size_t>(a)].depth) - rank(links_[static_cast<size_t>(b)].depth)) <= 1)
        acm_.set(a, b, PairRule::adjacent);
      else
        swept.emplace_back(a, b);
    }
  }
  if (!swept.empty()) {
    std::vector<int> first_body(static_cast<size_t>(n) + 1, 0);
    for (int i = 0; i < n; ++i) first_body[static_cast<size_t>(i) + 1] = first_body[static_cast<size_t>(i)] + static_cast<int>(links_[static_cast<size_t>(i)].bodies.size());
    std::vector<const CollisionBody*> body;
    for (const CollisionLink& l : links_)
      for (const CollisionBody& b : l.bodies) body.push_back(&b);
    std::vector<int> touched(swept.size(), 0);
    std::vector<Eigen::Isometry3d> T(body.size());
    FkWorkspace fk(robot_);
    std::mt19937_64 rng(options_.acm_seed);
    Eigen::VectorXd q(robot_.dof());
    fcl::CollisionRequestd request;
    for (int s = 0; s < options_.acm_samples; ++s) {
      for (int j = 0; j < robot_.dof(); ++j)
        q[j] = std::uniform_real_distribution<double>(robot_.actuated_joint(j).min, robot_.actuated_joint(j).max)(rng);
      const double jaw = robot_.gripper() ? std::uniform_real_distribution<double>(robot_.gripper()->min, robot_.gripper()->max)(rng) : 0.0;
      forward_kinematics(robot_, as_span(q), fk);
      body_poses(fk, jaw, T);
      for (size_t p = 0; p < swept.size(); ++p) {
        const auto [a, b] = swept[p];
        bool hit = false;
        for (int i = first_body[static_cast<size_t>(a)]; i < first_body[static_cast<size_t>(a) + 1] && !hit; ++i)
          for (int k = first_body[static_cast<size_t>(b)]; k < first_body[static_cast<size_t>(b) + 1] && !hit; ++k) {
            const auto& bi = *body[static_cast<size_t>(i)];
            const auto& bk = *body[static_cast<size_t>(k)];
            const double gap = (T[static_cast<size_t>(i)] * bi.bound_center_mm - T[static_cast<size_t>(k)] * bk.bound_center_mm).norm();
            if (gap > bi.bound_radius_mm + bk.bound_radius_mm) continue;
            fcl::CollisionResultd result;
            hit = fcl::collide(bi.geometry.get(), T[static_cast<size_t>(i)], bk.geometry.get(), T[static_cast<size_t>(k)], request, result) > 0;
          }
        touched[p] += hit;
      }
    }
    for (size_t p = 0; p < swept.size(); ++p) {
      if (touched[p] == 0) acm_.set(swept[p].first, swept[p].second, PairRule::never_touched);
      else if (touched[p] == options_.acm_samples) acm_.set(swept[p].first, swept[p].second, PairRule::always_touched);
    }
  }
  acm_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace telearm::planning
