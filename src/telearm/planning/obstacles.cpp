// Scene obstacles (see obstacles.hpp).
#include "telearm/planning/obstacles.hpp"

#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm::planning {
namespace {

template <class... F>
struct Overload : F... {
  using F::operator()...;
};
template <class... F>
Overload(F...) -> Overload<F...>;

void positive(double v, const std::string& who, const char* field) {
  if (!std::isfinite(v) || !(v > 0))
    throw std::invalid_argument(fmt::format("{}: '{}' must be a finite number > 0 mm, got {}", who, field, v));
}

void rigid(const Eigen::Isometry3d& T, const std::string& who, const char* field) {
  if (!T.matrix().allFinite()) throw std::invalid_argument(fmt::format("{}: '{}' must be finite", who, field));
  const double err = (T.linear().transpose() * T.linear() - Eigen::Matrix3d::Identity()).norm();
  if (err > 1e-6 || T.linear().determinant() < 0)
    throw std::invalid_argument(fmt::format("{}: '{}' must be a rotation (orthonormal, det +1), got |R^T R - I| = {:.3g}, det {:.3g}",
                                            who, field, err, T.linear().determinant()));
}

}  // namespace

BoxObstacle box_between(const Eigen::Vector3d& min_mm, const Eigen::Vector3d& max_mm) {
  BoxObstacle b;
  b.T_base_box.translation() = (min_mm + max_mm) / 2;
  b.size_mm = max_mm - min_mm;
  return b;
}

MeshObstacle box_as_mesh(const BoxObstacle& box) {
  MeshObstacle m;
  const Eigen::Vector3d h = box.size_mm / 2;
  for (int i = 0; i < 8; ++i)
    m.vertices_mm.push_back(box.T_base_box * Eigen::Vector3d((i & 1) ? h.x() : -h.x(), (i & 2) ? h.y() : -h.y(), (i & 4) ? h.z() : -h.z()));
  // Two triangles a face, wound outward: -x, +x, -y, +y, -z, +z.
  m.triangles = {{0, 4, 6}, {0, 6, 2}, {1, 3, 7}, {1, 7, 5}, {0, 1, 5}, {0, 5, 4},
                 {2, 6, 7}, {2, 7, 3}, {0, 2, 3}, {0, 3, 1}, {4, 5, 7}, {4, 7, 6}};
  return m;
}

const char* kind_name(const ObstacleShape& s) noexcept {
  return std::visit(Overload{[](const SphereObstacle&) { return "sphere"; }, [](const BoxObstacle&) { return "box"; },
                             [](const CylinderObstacle&) { return "cylinder"; }, [](const MeshObstacle&) { return "mesh"; }},
                    s);
}

std::string obstacle_label(const Obstacle& o, size_t index) {
  if (!o.name.empty()) return fmt::format("obstacle '{}'", o.name);
  return fmt::format("obstacle #{} ({})", index, kind_name(o.shape));
}

void validate(const Obstacle& o, size_t index) {
  const std::string who = obstacle_label(o, index);
  std::visit(Overload{
                 [&](const SphereObstacle& s) {
                   if (!s.center_mm.allFinite()) throw std::invalid_argument(fmt::format("{}: 'center_mm' must be 3 finite numbers", who));
                   positive(s.radius_mm, who, "radius_mm");
                 },
                 [&](const BoxObstacle& b) {
                   rigid(b.T_base_box, who, "T_base_box");
                   for (int i = 0; i < 3; ++i) positive(b.size_mm[i], who, "size_mm");
                 },
                 [&](const CylinderObstacle& c) {
                   rigid(c.T_base_cylinder, who, "T_base_cylinder");
                   positive(c.radius_mm, who, "radius_mm");
                   positive(c.length_mm, who, "length_mm");
                 },
                 [&](const MeshObstacle& m) {
                   if (m.triangles.empty()) throw std::invalid_argument(fmt::format("{}: a mesh needs at least one triangle, got none", who));
                   for (size_t v = 0; v < m.vertices_mm.size(); ++v)
                     if (!m.vertices_mm[v].allFinite())
                       throw std::invalid_argument(fmt::format("{}: vertex {} must be 3 finite numbers", who, v));
                   const int n = static_cast<int>(m.vertices_mm.size());
                   for (size_t t = 0; t < m.triangles.size(); ++t)
                     for (int k : m.triangles[t])
                       if (k < 0 || k >= n)
                         throw std::invalid_argument(
                             fmt::format("{}: triangle {} indexes vertex {}, expected 0..{} ({} vertices)", who, t, k, n - 1, n));
                 },
             },
             o.shape);
}

}  // namespace telearm::planning
