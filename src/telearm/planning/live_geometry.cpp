// The live query's own distances and sphere covers (see live_geometry.hpp).
#include "telearm/planning/live_geometry.hpp"

#include "telearm/motion/golden_section.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unordered_set>

#include <fmt/format.h>

namespace telearm::planning::live {
namespace {

using Eigen::Vector3d;

Vector3d closest_on_segment(const Vector3d& a, const Vector3d& b, const Vector3d& p) noexcept {
  const Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  if (len2 <= 0) return a;
  return a + std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) * ab;
}

// Ericson, Real-Time Collision Detection 5.1.9: the closest points of segments p1q1 and p2q2.
void closest_segment_segment(const Vector3d& p1, const Vector3d& q1, const Vector3d& p2, const Vector3d& q2, Vector3d& c1, Vector3d& c2) noexcept {
  const Vector3d d1 = q1 - p1, d2 = q2 - p2, r = p1 - p2;
  const double a = d1.squaredNorm(), e = d2.squaredNorm(), f = d2.dot(r);
  constexpr double eps = 1e-18;
  double s = 0, t = 0;
  if (a <= eps && e <= eps) {
  } else if (a <= eps) {
    t = std::clamp(f / e, 0.0, 1.0);
  } else {
    const double c = d1.dot(r);
    if (e <= eps) {
      s = std::clamp(-c / a, 0.0, 1.0);
    } else {
      const double b = d1.dot(d2), denom = a * e - b * b;
      s = denom > eps * a * e ? std::clamp((b * f - c * e) / denom, 0.0, 1.0) : 0.0;
      t = (b * s + f) / e;
      if (t < 0) {
        t = 0;
        s = std::clamp(-c / a, 0.0, 1.0);
      } else if (t > 1) {
        t = 1;
        s = std::clamp((b - c) / a, 0.0, 1.0);
      }
    }
  }
  c1 = p1 + d1 * s;
  c2 = p2 + d2 * t;
}

// Ericson 5.1.5: the closest point of triangle abc to p (build time only).
Vector3d closest_on_triangle(const Vector3d& p, const Vector3d& a, const Vector3d& b, const Vector3d& c) noexcept {
  const Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + d1 / (d1 - d3) * ab;
  const Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + d2 / (d2 - d6) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b);
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) {  // degenerate (zero area): the closest of its edges
    Vector3d best = closest_on_segment(a, b, p);
    for (const Vector3d& q : {closest_on_segment(b, c, p), closest_on_segment(a, c, p)})
      if ((q - p).squaredNorm() < (best - p).squaredNorm()) best = q;
    return best;
  }
  return a + ab * (vb / denom) + ac * (vc / denom);
}

// Fills `out` from the cores' closest points ca (on a) and cb (on b), growing by the radii.
void from_core_points(const Vector3d& ca, const Vector3d& cb, double ra, double rb, Result& out) noexcept {
  const Vector3d d = cb - ca;
  const double len = d.norm();
  const double dist = len - ra - rb;
  if (dist <= 0) {
    out.distance_mm = 0;
    out.contact = true;
    // A point of the overlap: on the segment between the cores where the two grown shapes meet.
    const Vector3d u = len > 0 ? Vector3d(d / len) : Vector3d::UnitX();
    out.point_a_mm = out.point_b_mm = len > 0 ? Vector3d(ca + u * std::clamp(ra + dist / 2, 0.0, len)) : ca;
    return;
  }
  const Vector3d u = d / len;
  out.distance_mm = dist;
  out.contact = false;
  out.point_a_mm = ca + u * ra;
  out.point_b_mm = cb - u * rb;
}

bool is_solid(Core::Kind k) noexcept { return k == Core::Kind::box || k == Core::Kind::cylinder; }

// The support point of a box or cylinder core (not grown) in direction d (base frame).
Vector3d support(const Core& c, const Vector3d& d) noexcept {
  const Vector3d l = c.T_base.linear().transpose() * d;
  Vector3d p;
  if (c.kind == Core::Kind::box) {
    p = Vector3d(l.x() >= 0 ? c.half_mm.x() : -c.half_mm.x(), l.y() >= 0 ? c.half_mm.y() : -c.half_mm.y(), l.z() >= 0 ? c.half_mm.z() : -c.half_mm.z());
  } else {
    const double rho = std::hypot(l.x(), l.y());
    p = rho > 0 ? Vector3d(l.x() * c.half_mm.x() / rho, l.y() * c.half_mm.x() / rho, 0) : Vector3d::Zero();
    p.z() = l.z() >= 0 ? c.half_mm.z() : -c.half_mm.z();
  }
  return c.T_base * p;
}

// Ericson 5.1.5 with the barycentric weights of the closest point of triangle abc to the origin.
void closest_on_triangle_weights(const Vector3d& a, const Vector3d& b, const Vector3d& c, double w[3]) noexcept {
  const Vector3d ab = b - a, ac = c - a, ap = -a;
  w[0] = w[1] = w[2] = 0;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return void(w[0] = 1);
  const Vector3d bp = -b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return void(w[1] = 1);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double t = d1 / (d1 - d3);
    w[0] = 1 - t;
    w[1] = t;
    return;
  }
  const Vector3d cp = -c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return void(w[2] = 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double t = d2 / (d2 - d6);
    w[0] = 1 - t;
    w[2] = t;
    return;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    w[1] = 1 - t;
    w[2] = t;
    return;
  }
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0)) return void(w[0] = 1);
  w[1] = vb / denom;
  w[2] = vc / denom;
  w[0] = 1 - w[1] - w[2];
}

struct SimplexVertex {
  Vector3d w, a, b;  // w = a - b: a on the first shape, b on the second
};

// The closest point of the simplex (1-4 vertices) to the origin: reduces it to the vertices
// that carry it and returns their weights. False when the origin is inside the tetrahedron.
bool reduce_simplex(std::array<SimplexVertex, 4>& s, int& n, std::array<double, 4>& lambda) noexcept {
  if (n == 1) {
    lambda[0] = 1;
    return true;
  }
  if (n == 2) {
    const Vector3d d = s[1].w - s[0].w;
    const double len2 = d.squaredNorm();
    const double t = len2 > 0 ? std::clamp(-s[0].w.dot(d) / len2, 0.0, 1.0) : 0.0;
    if (t <= 0) {
      n = 1;
      lambda[0] = 1;
    } else if (t >= 1) {
      s[0] = s[1];
      n = 1;
      lambda[0] = 1;
    } else {
      lambda[0] = 1 - t;
      lambda[1] = t;
    }
    return true;
  }
  const auto keep = [&](const int* idx, const double* w, int m) {
    std::array<SimplexVertex, 4> out;
    int k = 0;
    for (int i = 0; i < m; ++i)
      if (w[i] > 0) {
        out[static_cast<size_t>(k)] = s[static_cast<size_t>(idx[i])];
        lambda[static_cast<size_t>(k)] = w[i];
        ++k;
      }
    if (k == 0) {  // cannot happen (weights sum to 1); keep the first
      out[0] = s[static_cast<size_t>(idx[0])];
      lambda[0] = 1;
      k = 1;
    }
    s = out;
    n = k;
  };
  if (n == 3) {
    double w[3];
    closest_on_triangle_weights(s[0].w, s[1].w, s[2].w, w);
    const int idx[3] = {0, 1, 2};
    keep(idx, w, 3);
    return true;
  }
  // A tetrahedron: the origin inside it, or the closest of the faces it lies outside of.
  static constexpr int faces[4][4] = {{0, 1, 2, 3}, {0, 1, 3, 2}, {0, 2, 3, 1}, {1, 2, 3, 0}};  // three corners, the opposite one
  double best = INFINITY;
  int best_face = -1;
  double best_w[3] = {1, 0, 0};
  for (int f = 0; f < 4; ++f) {
    const Vector3d& a = s[static_cast<size_t>(faces[f][0])].w;
    const Vector3d& b = s[static_cast<size_t>(faces[f][1])].w;
    const Vector3d& c = s[static_cast<size_t>(faces[f][2])].w;
    const Vector3d& d = s[static_cast<size_t>(faces[f][3])].w;
    const Vector3d nrm = (b - a).cross(c - a);
    const double side_origin = -a.dot(nrm), side_d = (d - a).dot(nrm);
    if (side_origin * side_d > 0) continue;  // the origin on the inner side of this face
    double w[3];
    closest_on_triangle_weights(a, b, c, w);
    const double dist2 = (w[0] * a + w[1] * b + w[2] * c).squaredNorm();
    if (dist2 < best) {
      best = dist2;
      best_face = f;
      std::copy(w, w + 3, best_w);
    }
  }
  if (best_face < 0) {
    // Inside: the origin's barycentric weights in the tetrahedron.
    Eigen::Matrix3d m;
    m << s[1].w - s[0].w, s[2].w - s[0].w, s[3].w - s[0].w;
    const Vector3d x = m.colPivHouseholderQr().solve(-s[0].w);
    lambda = {1 - x.sum(), x[0], x[1], x[2]};
    return false;
  }
  keep(faces[best_face], best_w, 3);
  return true;
}

// GJK (Gilbert, Johnson, Keerthi) between two solids on their support functions, with a
// fixed-size simplex. The distance returned is the largest lower bound seen (v.w / |v|), so it is
// never above the true one; it stops when that is within kGjkRelative of the upper bound |v|.
constexpr double kGjkRelative = 1e-10;
constexpr int kGjkIterations = 128;
void gjk(const Core& A, const Core& B, Result& out) noexcept {
  std::array<SimplexVertex, 4> s;
  std::array<double, 4> lambda{1, 0, 0, 0};
  int n = 1;
  Vector3d d = B.T_base.translation() - A.T_base.translation();
  if (d.squaredNorm() == 0) d = Vector3d::UnitX();
  s[0].a = support(A, d);
  s[0].b = support(B, -d);
  s[0].w = s[0].a - s[0].b;
  Vector3d v = s[0].w;
  double lower = 0;
  bool inside = false;
  for (int it = 0; it < kGjkIterations; ++it) {
    const double vv = v.squaredNorm();
    if (vv <= 1e-24) {
      inside = true;
      break;
    }
    SimplexVertex x;
    x.a = support(A, -v);
    x.b = support(B, v);
    x.w = x.a - x.b;
    const double vw = v.dot(x.w);
    if (vw > 0) lower = std::max(lower, vw / std::sqrt(vv));
    if (vv - vw <= kGjkRelative * vv) break;
    const std::array<SimplexVertex, 4> s_before = s;
    const std::array<double, 4> lambda_before = lambda;
    const int n_before = n;
    s[static_cast<size_t>(n++)] = x;
    if (!reduce_simplex(s, n, lambda)) {
      // The origin in the tetrahedron: contact, unless a lower bound above 0 was seen (a
      // separating direction: then the tetrahedron is a flat one misjudged by rounding, and
      // the last simplex stands).
      if (lower > 0) {
        s = s_before;
        lambda = lambda_before;
        n = n_before;
      } else {
        inside = true;
      }
      break;
    }
    v = Vector3d::Zero();
    for (int i = 0; i < n; ++i) v += lambda[static_cast<size_t>(i)] * s[static_cast<size_t>(i)].w;
  }
  Vector3d pa = Vector3d::Zero(), pb = Vector3d::Zero();
  for (int i = 0; i < n; ++i) {
    pa += lambda[static_cast<size_t>(i)] * s[static_cast<size_t>(i)].a;
    pb += lambda[static_cast<size_t>(i)] * s[static_cast<size_t>(i)].b;
  }
  if (inside || lower <= 0) {
    out.distance_mm = 0;
    out.contact = true;
    out.point_a_mm = out.point_b_mm = (pa + pb) / 2;  // the weights put pa = pb in both
    return;
  }
  out.distance_mm = lower;
  out.contact = false;
  out.point_a_mm = pa;
  out.point_b_mm = pb;
}

}  // namespace

Vector3d closest_on_core(const Core& c, const Vector3d& p) noexcept {
  switch (c.kind) {
    case Core::Kind::point: return c.a_mm;
    case Core::Kind::segment: return closest_on_segment(c.a_mm, c.b_mm, p);
    case Core::Kind::box: {
      const Vector3d l = c.T_base.linear().transpose() * (p - c.T_base.translation());
      return c.T_base * l.cwiseMax(-c.half_mm).cwiseMin(c.half_mm);
    }
    case Core::Kind::cylinder: {
      Vector3d l = c.T_base.linear().transpose() * (p - c.T_base.translation());
      const double rho = std::hypot(l.x(), l.y());
      if (rho > c.half_mm.x()) {
        l.x() *= c.half_mm.x() / rho;
        l.y() *= c.half_mm.x() / rho;
      }
      l.z() = std::clamp(l.z(), -c.half_mm.z(), c.half_mm.z());
      return c.T_base * l;
    }
  }
  return p;
}

bool core_distance(const Core& a, const Core& b, Result& out) noexcept {
  using K = Core::Kind;
  if (is_solid(a.kind) && is_solid(b.kind)) {
    gjk(a, b, out);
    return true;
  }
  if (a.kind == K::point) {
    from_core_points(a.a_mm, closest_on_core(b, a.a_mm), a.radius_mm, b.radius_mm, out);
    return true;
  }
  if (b.kind == K::point) {
    from_core_points(closest_on_core(a, b.a_mm), b.a_mm, a.radius_mm, b.radius_mm, out);
    return true;
  }
  if (a.kind == K::segment && b.kind == K::segment) {
    Vector3d ca, cb;
    closest_segment_segment(a.a_mm, a.b_mm, b.a_mm, b.b_mm, ca, cb);
    from_core_points(ca, cb, a.radius_mm, b.radius_mm, out);
    return true;
  }
  // A segment against a box or cylinder: the distance from a point of the segment to the solid is
  // convex along it (the distance to a convex set is a convex function), so a golden-section
  // search brackets its minimiser; where the segment enters the solid the minimum is 0.
  const bool seg_first = a.kind == K::segment;
  const Core& seg = seg_first ? a : b;
  const Core& solid = seg_first ? b : a;
  const Vector3d d = seg.b_mm - seg.a_mm;
  const auto f = [&](double t) { return (closest_on_core(solid, seg.a_mm + t * d) - (seg.a_mm + t * d)).squaredNorm(); };
  const motion::LineMinimum m = motion::golden_section_min(f, kGoldenSteps);
  const double t = m.t;
  const Vector3d ps = seg.a_mm + t * d;
  const Vector3d pc = closest_on_core(solid, ps);
  if (seg_first) from_core_points(ps, pc, seg.radius_mm, solid.radius_mm, out);
  else from_core_points(pc, ps, solid.radius_mm, seg.radius_mm, out);
  return true;
}

SphereTree::SphereTree(std::span<const Vector3d> vertices_mm, std::span<const std::array<int, 3>> triangles, double cell_mm) {
  if (!(cell_mm > 0) || !std::isfinite(cell_mm)) throw std::invalid_argument(fmt::format("sphere cover: the cell must be a finite size > 0 mm, got {}", cell_mm));
  if (triangles.empty()) throw std::invalid_argument("sphere cover: expected a mesh with at least one triangle, got none");
  radius_mm_ = cell_mm * std::sqrt(3.0) / 2;
  // Cells by integer coordinates (21 bits each, offset so negative ones pack too).
  constexpr std::int64_t kOffset = 1 << 20;
  const auto key = [&](std::int64_t x, std::int64_t y, std::int64_t z) { return ((x + kOffset) << 42) | ((y + kOffset) << 21) | (z + kOffset); };
  std::unordered_set<std::int64_t> cells;
  for (const auto& t : triangles) {
    for (int k = 0; k < 3; ++k)
      if (t[static_cast<size_t>(k)] < 0 || static_cast<size_t>(t[static_cast<size_t>(k)]) >= vertices_mm.size())
        throw std::invalid_argument(fmt::format("sphere cover: triangle corner index {} is outside the {} vertices", t[static_cast<size_t>(k)], vertices_mm.size()));
    const Vector3d& a = vertices_mm[static_cast<size_t>(t[0])];
    const Vector3d& b = vertices_mm[static_cast<size_t>(t[1])];
    const Vector3d& c = vertices_mm[static_cast<size_t>(t[2])];
    const Eigen::Array3d lo = (a.cwiseMin(b).cwiseMin(c).array() / cell_mm).floor();
    const Eigen::Array3d hi = (a.cwiseMax(b).cwiseMax(c).array() / cell_mm).floor();
    if ((hi - lo).maxCoeff() > 1e6 || lo.abs().maxCoeff() > 1e6)
      throw std::invalid_argument(fmt::format("sphere cover: the mesh spans more than 10^6 cells of {} mm", cell_mm));
    for (auto x = static_cast<std::int64_t>(lo.x()); x <= static_cast<std::int64_t>(hi.x()); ++x)
      for (auto y = static_cast<std::int64_t>(lo.y()); y <= static_cast<std::int64_t>(hi.y()); ++y)
        for (auto z = static_cast<std::int64_t>(lo.z()); z <= static_cast<std::int64_t>(hi.z()); ++z) {
          const Vector3d centre = (Eigen::Array3d(static_cast<double>(x), static_cast<double>(y), static_cast<double>(z)) + 0.5) * cell_mm;
          if ((closest_on_triangle(centre, a, b, c) - centre).norm() <= radius_mm_) cells.insert(key(x, y, z));
        }
  }
  std::vector<std::int64_t> sorted(cells.begin(), cells.end());
  std::sort(sorted.begin(), sorted.end());  // a deterministic order
  centers_mm_.reserve(sorted.size());
  constexpr std::int64_t kMask = (std::int64_t{1} << 21) - 1;
  for (std::int64_t k : sorted)
    centers_mm_.push_back((Eigen::Array3d(static_cast<double>(((k >> 42) & kMask) - kOffset), static_cast<double>(((k >> 21) & kMask) - kOffset),
                                          static_cast<double>((k & kMask) - kOffset)) +
                           0.5) *
                          cell_mm);
  nodes_.reserve(2 * centers_mm_.size() / 2 + 2);
  build(0, static_cast<int>(centers_mm_.size()), 1);
  if (depth_ > kMaxDepth) throw std::invalid_argument(fmt::format("sphere cover: the hierarchy is {} deep, over {}", depth_, kMaxDepth));
}

int SphereTree::build(int first, int count, int depth) {
  depth_ = std::max(depth_, depth);
  const auto begin = centers_mm_.begin() + first, end = begin + count;
  Eigen::Vector3d lo = *begin, hi = *begin;
  for (auto it = begin; it != end; ++it) {
    lo = lo.cwiseMin(*it);
    hi = hi.cwiseMax(*it);
  }
  Node n{(lo + hi) / 2, 0, first, 0, -1, -1};
  for (auto it = begin; it != end; ++it) n.radius_mm = std::max(n.radius_mm, (*it - n.center_mm).norm());
  n.radius_mm += radius_mm_;
  const int index = static_cast<int>(nodes_.size());
  nodes_.push_back(n);
  constexpr int kLeafSpheres = 4;
  if (count <= kLeafSpheres) {
    nodes_[static_cast<size_t>(index)].count = count;
    return index;
  }
  int axis = 0;
  (hi - lo).maxCoeff(&axis);
  const int half = count / 2;
  std::nth_element(begin, begin + half, end, [axis](const Vector3d& p, const Vector3d& q) { return p[axis] < q[axis]; });
  const int left = build(first, half, depth + 1);
  const int right = build(first + half, count - half, depth + 1);
  nodes_[static_cast<size_t>(index)].left = left;
  nodes_[static_cast<size_t>(index)].right = right;
  return index;
}

bool SphereTree::distance(const Eigen::Isometry3d& T_base_tree, const Core& core, Result& out) const noexcept {
  if (nodes_.empty() || out.contact) return false;
  // The core brought into the tree's frame once (not every centre into the base frame); the
  // witnesses go back at the end.
  const Eigen::Isometry3d T_tree_base = T_base_tree.inverse(Eigen::Isometry);
  Core c = core;
  c.a_mm = T_tree_base * core.a_mm;
  c.b_mm = T_tree_base * core.b_mm;
  c.T_base = T_tree_base * core.T_base;
  // A node's spheres are no closer than its bound (the distance from its centre to the core
  // less both radii): nodes that cannot beat the best so far are skipped.
  const auto lower = [&](const Node& n) { return (closest_on_core(c, n.center_mm) - n.center_mm).norm() - n.radius_mm - c.radius_mm; };
  struct Entry {
    int node;
    double lower_mm;
  };
  std::array<Entry, kMaxDepth + 2> stack;
  int top = 0;
  stack[static_cast<size_t>(top++)] = {0, lower(nodes_[0])};
  bool found = false;
  Result local;
  local.distance_mm = out.distance_mm;
  while (top > 0) {
    const Entry e = stack[static_cast<size_t>(--top)];
    if (e.lower_mm >= local.distance_mm) continue;
    const Node& n = nodes_[static_cast<size_t>(e.node)];
    if (n.count > 0) {
      for (int i = n.first; i < n.first + n.count; ++i) {
        const Vector3d& s = centers_mm_[static_cast<size_t>(i)];
        const Vector3d q = closest_on_core(c, s);
        if ((q - s).norm() - radius_mm_ - c.radius_mm >= local.distance_mm) continue;
        from_core_points(s, q, radius_mm_, c.radius_mm, local);
        found = true;
        if (local.contact) break;
      }
      if (local.contact) break;
      continue;
    }
    // The nearer child last (popped first), so the best falls fast and prunes the other.
    const Entry l{n.left, lower(nodes_[static_cast<size_t>(n.left)])}, r{n.right, lower(nodes_[static_cast<size_t>(n.right)])};
    const bool left_first = l.lower_mm < r.lower_mm;
    stack[static_cast<size_t>(top++)] = left_first ? r : l;
    stack[static_cast<size_t>(top++)] = left_first ? l : r;
  }
  if (!found) return false;
  out.distance_mm = local.distance_mm;
  out.contact = local.contact;
  out.point_a_mm = T_base_tree * local.point_a_mm;
  out.point_b_mm = T_base_tree * local.point_b_mm;
  return true;
}

bool SphereTree::distance(const Eigen::Isometry3d& T_base_tree, const SphereTree& other, const Eigen::Isometry3d& T_base_other, Result& out) const noexcept {
  if (nodes_.empty() || other.nodes_.empty() || out.contact) return false;
  // Everything in this tree's frame: only the other's centres move.
  const Eigen::Isometry3d T = T_base_tree.inverse(Eigen::Isometry) * T_base_other;
  struct Entry {
    int a, b;
    double lower_mm;
  };
  const auto gap = [&](int a, int b) {
    const Node& na = nodes_[static_cast<size_t>(a)];
    const Node& nb = other.nodes_[static_cast<size_t>(b)];
    return Entry{a, b, (na.center_mm - T * nb.center_mm).norm() - na.radius_mm - nb.radius_mm};
  };
  // Each step replaces a pair by at most two (one side split), so the stack never holds more
  // than the two depths together plus one.
  std::array<Entry, 2 * kMaxDepth + 4> stack;
  int top = 0;
  stack[static_cast<size_t>(top++)] = gap(0, 0);
  bool found = false;
  Result local;
  local.distance_mm = out.distance_mm;
  while (top > 0 && !local.contact) {
    const Entry p = stack[static_cast<size_t>(--top)];
    if (p.lower_mm >= local.distance_mm) continue;
    const Node& na = nodes_[static_cast<size_t>(p.a)];
    const Node& nb = other.nodes_[static_cast<size_t>(p.b)];
    if (na.count > 0 && nb.count > 0) {
      for (int j = nb.first; j < nb.first + nb.count && !local.contact; ++j) {
        const Vector3d sb = T * other.centers_mm_[static_cast<size_t>(j)];
        for (int i = na.first; i < na.first + na.count; ++i) {
          const Vector3d& sa = centers_mm_[static_cast<size_t>(i)];
          if ((sa - sb).norm() - radius_mm_ - other.radius_mm_ >= local.distance_mm) continue;
          from_core_points(sa, sb, radius_mm_, other.radius_mm_, local);
          found = true;
          if (local.contact) break;
        }
      }
      continue;
    }
    // Split the larger inner node.
    const bool split_a = nb.count > 0 || (na.count == 0 && na.radius_mm >= nb.radius_mm);
    Entry first = split_a ? gap(na.left, p.b) : gap(p.a, nb.left);
    Entry second = split_a ? gap(na.right, p.b) : gap(p.a, nb.right);
    if (first.lower_mm < second.lower_mm) std::swap(first, second);
    stack[static_cast<size_t>(top++)] = first;
    stack[static_cast<size_t>(top++)] = second;
  }
  if (!found) return false;
  out.distance_mm = local.distance_mm;
  out.contact = local.contact;
  out.point_a_mm = T_base_tree * local.point_a_mm;
  out.point_b_mm = T_base_tree * local.point_b_mm;
  return true;
}

}  // namespace telearm::planning::live
