// Virtual fixtures (see fixtures.hpp for the contract).
#include "telearm/motion/fixtures.hpp"

#include "telearm/motion/golden_section.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

namespace telearm::motion {
namespace {

void finite(const Eigen::Vector3d& v, const char* fixture, const char* field) {
  if (!v.allFinite()) throw std::invalid_argument(fmt::format("{}: '{}' must be 3 finite numbers", fixture, field));
}
void unit_like(const Eigen::Vector3d& v, const char* fixture, const char* field) {
  finite(v, fixture, field);
  if (v.norm() < 1e-9) throw std::invalid_argument(fmt::format("{}: '{}' must be a non-zero vector", fixture, field));
}
void ordered(const Eigen::Vector3d& mn, const Eigen::Vector3d& mx, const char* fixture) {
  finite(mn, fixture, "min");
  finite(mx, fixture, "max");
  for (int i = 0; i < 3; ++i)
    if (mn[i] > mx[i])
      throw std::invalid_argument(fmt::format("{}: min must be <= max on every axis, got min {} > max {} on axis {}", fixture, mn[i], mx[i], "xyz"[i]));
}

// Outward unit normal of the box face nearest p and the distance to that face (p inside).
Eigen::Vector3d nearest_face(const Eigen::Vector3d& p, const KeepOutBox& b, double& depth) {
  depth = INFINITY;
  Eigen::Vector3d n = Eigen::Vector3d::UnitZ();
  for (int i = 0; i < 3; ++i) {
    const double to_min = p[i] - b.min[i], to_max = b.max[i] - p[i];
    if (to_min < depth) {
      depth = to_min;
      n = -Eigen::Vector3d::Unit(i);
    }
    if (to_max < depth) {
      depth = to_max;
      n = Eigen::Vector3d::Unit(i);
    }
  }
  return n;
}

bool inside_open(const Eigen::Vector3d& p, const KeepOutBox& b) {
  return (p.array() > b.min.array()).all() && (p.array() < b.max.array()).all();
}

// Keep-out sphere: remove the inward part of the step at the contact, then put a point that
// curvature left inside back on the surface along its own radius (short, since the slide
// started on the surface).
Eigen::Vector3d slide_sphere(const KeepOutSphere& s, const Eigen::Vector3d& from, const Eigen::Vector3d& target, bool& blocked) {
  if ((target - s.center).norm() >= s.radius) return target;
  blocked = true;
  const Eigen::Vector3d d = target - from, m = from - s.center;
  const double A = d.squaredNorm(), B = 2 * m.dot(d), C = m.squaredNorm() - s.radius * s.radius;
  if (C < -1e-9) {
    // Already inside (the region was placed over the tool): never jump out, only allow motion
    // that does not go deeper, so the operator can back out.
    const double mn = m.norm();
    const Eigen::Vector3d n = mn > 1e-12 ? Eigen::Vector3d(m / mn) : Eigen::Vector3d::UnitZ();
    return from + d - std::min(0.0, d.dot(n)) * n;
  }
  // Where does the straight step first touch the sphere? Solve |from + t d - c| = r.
  double t_hit = 0;
  if (A > 0 && C > 0) {
    const double disc = std::max(0.0, B * B - 4 * A * C);
    t_hit = std::clamp((-B - std::sqrt(disc)) / (2 * A), 0.0, 1.0);
  }
  const Eigen::Vector3d contact = from + t_hit * d;
  Eigen::Vector3d n = contact - s.center;
  const double nn = n.norm();
  n = nn > 1e-12 ? Eigen::Vector3d(n / nn) : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d rest = (1 - t_hit) * d;
  const Eigen::Vector3d tangent = rest - std::min(0.0, rest.dot(n)) * n;
  Eigen::Vector3d p = contact + tangent;
  const Eigen::Vector3d r = p - s.center;
  const double rn = r.norm();
  if (rn < s.radius) p = s.center + (rn > 1e-12 ? Eigen::Vector3d(r / rn) : n) * s.radius;
  return p;
}

Eigen::Vector3d slide_box(const KeepOutBox& b, const Eigen::Vector3d& from, const Eigen::Vector3d& target, bool& blocked) {
  if (!inside_open(target, b)) return target;
  blocked = true;
  const Eigen::Vector3d d = target - from;
  if (inside_open(from, b)) {  // already inside: allow only motion that does not go deeper
    double depth;
    const Eigen::Vector3d n = nearest_face(from, b, depth);
    return from + d - std::min(0.0, d.dot(n)) * n;
  }
  // Entry point of the step into the box (slab method), then drop the inward component.
  double t_enter = 0;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-15) continue;
    const double t0 = (b.min[i] - from[i]) / d[i], t1 = (b.max[i] - from[i]) / d[i];
    t_enter = std::max(t_enter, std::min(t0, t1));
  }
  t_enter = std::clamp(t_enter, 0.0, 1.0);
  const Eigen::Vector3d contact = from + t_enter * d;
  double depth;
  const Eigen::Vector3d n = nearest_face(contact, b, depth);
  const Eigen::Vector3d rest = (1 - t_enter) * d;
  Eigen::Vector3d p = contact + rest - std::min(0.0, rest.dot(n)) * n;
  if (inside_open(p, b)) {  // still inside (numerical edge): put it on the nearest face
    const Eigen::Vector3d nf = nearest_face(p, b, depth);
    p += nf * depth;
  }
  return p;
}

}  // namespace

void validate(const Fixture& f) {
  std::visit(
      [](const auto& x) {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, PlaneFixture>) {
          finite(x.point, "plane", "point");
          unit_like(x.normal, "plane", "normal");
        } else if constexpr (std::is_same_v<T, LineFixture>) {
          finite(x.point, "line", "point");
          unit_like(x.direction, "line", "direction");
        } else if constexpr (std::is_same_v<T, KeepInBox>) {
          ordered(x.min, x.max, "keep-in box");
        } else if constexpr (std::is_same_v<T, KeepOutSphere>) {
          finite(x.center, "keep-out sphere", "center");
          if (!(std::isfinite(x.radius) && x.radius > 0))
            throw std::invalid_argument(fmt::format("keep-out sphere: 'radius' must be a finite number > 0, got {}", x.radius));
        } else {
          ordered(x.min, x.max, "keep-out box");
        }
      },
      f);
}

FixtureResult apply_fixtures(const std::vector<Fixture>& fixtures, const Eigen::Vector3d& from, const Eigen::Vector3d& target) {
  FixtureResult r{target, false, false};
  for (const Fixture& f : fixtures) {
    const Eigen::Vector3d before = r.position;
    std::visit(
        [&](const auto& x) {
          using T = std::decay_t<decltype(x)>;
          if constexpr (std::is_same_v<T, PlaneFixture>) {
            const Eigen::Vector3d n = x.normal.normalized();
            r.position -= (r.position - x.point).dot(n) * n;
          } else if constexpr (std::is_same_v<T, LineFixture>) {
            const Eigen::Vector3d u = x.direction.normalized();
            r.position = x.point + (r.position - x.point).dot(u) * u;
          } else if constexpr (std::is_same_v<T, KeepInBox>) {
            r.position = r.position.cwiseMax(x.min).cwiseMin(x.max);
          } else if constexpr (std::is_same_v<T, KeepOutSphere>) {
            r.position = slide_sphere(x, from, r.position, r.blocked);
          } else {
            r.position = slide_box(x, from, r.position, r.blocked);
          }
        },
        f);
    if (r.position != before) r.constrained = true;
  }
  return r;
}

double point_segment_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) noexcept {
  const Eigen::Vector3d ab = b - a;
  const double L2 = ab.squaredNorm();
  const double t = L2 > 0 ? std::clamp((p - a).dot(ab) / L2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

double capsule_sphere_clearance(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r, const KeepOutSphere& s) noexcept {
  return point_segment_distance(s.center, a, b) - r - s.radius;
}

double point_box_distance(const Eigen::Vector3d& p, const Eigen::Vector3d& min, const Eigen::Vector3d& max) noexcept {
  return (p.cwiseMax(min).cwiseMin(max) - p).norm();
}

double capsule_box_clearance(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double r, const KeepOutBox& box) noexcept {
  // The distance from a point on the segment to a convex box is convex in the segment
  // parameter: golden-section search finds its minimum to 1e-12 of the segment length.
  auto f = [&](double t) { return point_box_distance(a + t * (b - a), box.min, box.max); };
  return golden_section_min(f, 80).f - r;
}

}  // namespace telearm::motion
