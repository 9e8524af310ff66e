// Collision and distance queries (see collision_checker.hpp).
#include "telearm/planning/collision_checker.hpp"

#include "telearm/motion/fixtures.hpp"

#include <fcl/geometry/bvh/BVH_model.h>
#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/cylinder.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/math/bv/OBBRSS.h>
#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/distance.h>

#include <algorithm>
#include <stdexcept>

#include <fcl/geometry/shape/ellipsoid.h>
#include <fmt/format.h>

namespace telearm::planning {
namespace {

using Geometry = fcl::CollisionGeometry<double>;

template <class... F>
struct Overload : F... {
  using F::operator()...;
};
template <class... F>
Overload(F...) -> Overload<F...>;

std::shared_ptr<const Geometry> with_aabb(std::shared_ptr<Geometry> g) {
  g->computeLocalAABB();
  return g;
}

// The body grown by `pad` (a superset of its Minkowski sum with a ball of that radius: boxes
// and cylinders grow along their axes too). Meshes cannot be grown: null, and their checks
// measure the distance against the padding instead.
std::shared_ptr<const Geometry> grown(BodyKind kind, const std::shared_ptr<const Geometry>& g, double pad) {
  if (pad <= 0) return g;
  switch (kind) {
    case BodyKind::box: {
      const auto& b = static_cast<const fcl::Boxd&>(*g);
      return with_aabb(std::make_shared<fcl::Boxd>(b.side + Eigen::Vector3d::Constant(2 * pad)));
    }
    case BodyKind::cylinder: {
      const auto& c = static_cast<const fcl::Cylinderd&>(*g);
      return with_aabb(std::make_shared<fcl::Cylinderd>(c.radius + pad, c.lz + 2 * pad));
    }
    case BodyKind::sphere: return with_aabb(std::make_shared<fcl::Sphered>(static_cast<const fcl::Sphered&>(*g).radius + pad));
    case BodyKind::capsule: {
      const auto& c = static_cast<const fcl::Capsuled&>(*g);
      return with_aabb(std::make_shared<fcl::Capsuled>(c.radius + pad, c.lz));
    }
    case BodyKind::mesh: return nullptr;
  }
  return nullptr;
}

bool fcl_collide(const Geometry* a, const Eigen::Isometry3d& Ta, const Geometry* b, const Eigen::Isometry3d& Tb) {
  static const fcl::CollisionRequestd request;
  fcl::CollisionResultd result;
  return fcl::collide(a, Ta, b, Tb, request, result) > 0;
}

// A padding check for meshes (which cannot be grown): closer than `pad`? The BVH traversal may
// stop early with an answer up to `pad` too large (abs_err), so it is compared with 2 pad: every
// state closer than pad is refused, some up to 2 pad are too (conservative). On the SO-101's
// meshes this is several times faster than the exact distance.
bool fcl_closer_than(const Geometry* a, const Eigen::Isometry3d& Ta, const Geometry* b, const Eigen::Isometry3d& Tb, double pad) {
  if (fcl_collide(a, Ta, b, Tb)) return true;
  fcl::DistanceRequestd request(false, false, 0.0, pad);
  fcl::DistanceResultd result;
  return fcl::distance(a, Ta, b, Tb, request, result) < 2 * pad;
}

}  // namespace

CheckerWorkspace::CheckerWorkspace(const CollisionChecker& checker)
    : fk(checker.model().robot()),
      T_base_body(static_cast<size_t>(checker.model().bodies())),
      bound_center_mm(T_base_body.size()),
      segment_a_mm(T_base_body.size()),
      segment_b_mm(T_base_body.size()) {}

CollisionChecker::CollisionChecker(std::shared_ptr<const CollisionModel> model, std::vector<Obstacle> scene, CheckerOptions options)
    : model_(std::move(model)), scene_(std::move(scene)), options_(options) {
  if (!model_) throw std::invalid_argument("collision checker: no collision model given");
  if (!std::isfinite(options_.padding_mm) || options_.padding_mm < 0)
    throw std::invalid_argument(fmt::format("collision checker: padding_mm must be a finite number >= 0, got {}", options_.padding_mm));
  const RobotModel& robot = model_->robot();
  if (const auto& g = robot.gripper()) {
    gripper_value_ = options_.gripper_value.value_or(g->min);
    if (!(gripper_value_ >= g->min && gripper_value_ <= g->max))
      throw std::invalid_argument(fmt::format("collision checker: gripper_value must be within the jaw's limits [{}, {}], got {}", g->min, g->max, gripper_value_));
  }
  const double pad = options_.padding_mm;
  link_bodies_.resize(model_->links().size());
  for (size_t l = 0; l < model_->links().size(); ++l) {
    const CollisionLink& link = model_->links()[l];
    for (const CollisionBody& b : link.bodies) {
      Body body;
      body.link = static_cast<int>(l);
      body.kind = b.kind;
      body.exact = b.geometry;
      if (b.kind == BodyKind::sphere) {
        const double r = static_cast<const fcl::Sphered&>(*b.geometry).radius;
        body.against_mesh = with_aabb(std::make_shared<fcl::Ellipsoidd>(r, r, r));
      }
      body.coarse = b.coarse;
      body.coarse_error_mm = b.coarse_error_mm;
      body.spheres = b.spheres;
      switch (b.kind) {
        case BodyKind::box: body.half_mm = static_cast<const fcl::Boxd&>(*b.geometry).side / 2; break;
        case BodyKind::cylinder: {
          const auto& c = static_cast<const fcl::Cylinderd&>(*b.geometry);
          body.half_mm = Eigen::Vector3d(c.radius, c.radius, c.lz / 2);
          break;
        }
        case BodyKind::sphere: body.radius_mm = static_cast<const fcl::Sphered&>(*b.geometry).radius; break;
        case BodyKind::mesh:
        case BodyKind::capsule: break;
      }
      body.padded = grown(b.kind, b.geometry, pad);
      body.padded2 = grown(b.kind, b.geometry, 2 * pad);
      body.bound_radius_mm = b.bound_radius_mm;
      body.capsule_radius_mm = link.capsule_radius_mm;
      link_bodies_[l].push_back(static_cast<int>(bodies_.size()));
      bodies_.push_back(std::move(body));
    }
  }
  for (size_t i = 0; i < scene_.size(); ++i) {
    validate(scene_[i], i);
    Scene s;
    std::visit(Overload{
                   [&](const SphereObstacle& o) {
                     s.core.kind = live::Core::Kind::point;
                     s.core.a_mm = o.center_mm;
                     s.core.radius_mm = o.radius_mm;
                     s.geometry = with_aabb(std::make_shared<fcl::Sphered>(o.radius_mm));
                     s.against_mesh = with_aabb(std::make_shared<fcl::Ellipsoidd>(o.radius_mm, o.radius_mm, o.radius_mm));
                     s.T_base.translation() = o.center_mm;
                     s.own_sphere = true;
                   },
                   [&](const BoxObstacle& o) {
                     s.core.kind = live::Core::Kind::box;
                     s.core.T_base = o.T_base_box;
                     s.core.half_mm = o.size_mm / 2;
                     s.geometry = with_aabb(std::make_shared<fcl::Boxd>(o.size_mm));
                     s.T_base = o.T_base_box;
                   },
                   [&](const CylinderObstacle& o) {
                     s.core.kind = live::Core::Kind::cylinder;
                     s.core.T_base = o.T_base_cylinder;
                     s.core.half_mm = Eigen::Vector3d(o.radius_mm, o.radius_mm, o.length_mm / 2);
                     s.geometry = with_aabb(std::make_shared<fcl::Cylinderd>(o.radius_mm, o.length_mm));
                     s.T_base = o.T_base_cylinder;
                   },
                   [&](const MeshObstacle& o) {
                     s.spheres = std::make_shared<const live::SphereTree>(o.vertices_mm, o.triangles, kLiveSphereCell_mm);
                     auto bvh = std::make_shared<fcl::BVHModel<fcl::OBBRSSd>>();
                     std::vector<fcl::Vector3d> ps(o.vertices_mm.begin(), o.vertices_mm.end());
                     std::vector<fcl::Triangle> ts;
                     for (const auto& t : o.triangles) ts.emplace_back(static_cast<size_t>(t[0]), static_cast<size_t>(t[1]), static_cast<size_t>(t[2]));
                     bvh->beginModel(static_cast<int>(ts.size()), static_cast<int>(ps.size()));
                     bvh->addSubModel(ps, ts);
                     bvh->endModel();
                     bvh->computeLocalAABB();
                     s.geometry = bvh;
                   },
               },
               scene_[i].shape);
    const BodyKind kind = std::visit(Overload{[](const SphereObstacle&) { return BodyKind::sphere; }, [](const BoxObstacle&) { return BodyKind::box; },
                                              [](const CylinderObstacle&) { return BodyKind::cylinder; }, [](const MeshObstacle&) { return BodyKind::mesh; }},
                                     scene_[i].shape);
    s.padded = grown(kind, s.geometry, pad);
    s.bound_center_mm = s.T_base * s.geometry->aabb_center;
    s.bound_radius_mm = s.geometry->aabb_radius;
    objects_.push_back(std::move(s));
  }
  // The live query's error bound: the two sides' sphere diameters over the pairs it measures.
  double link_error = 0, obstacle_error = 0;
  for (size_t b = 0; b < bodies_.size(); ++b) {
    const Body& body = bodies_[b];
    if (model_->links()[static_cast<size_t>(body.link)].depth == 0) continue;
    link_error = std::max(link_error, options_.own_live_code ? (body.spheres ? body.spheres->error_mm() : 0.0) : body.coarse_error_mm);
  }
  for (const Scene& s : objects_) obstacle_error = std::max(obstacle_error, options_.own_live_code && s.spheres ? s.spheres->error_mm() : 0.0);
  live_error_mm_ = link_error + obstacle_error;
  for (const auto& [la, lb] : model_->self_pairs())
    for (int a : link_bodies_[static_cast<size_t>(la)])
      for (int b : link_bodies_[static_cast<size_t>(lb)]) {
        const Body &A = bodies_[static_cast<size_t>(a)], &B = bodies_[static_cast<size_t>(b)];
        const auto e = [&](const Body& x) { return options_.own_live_code ? (x.spheres ? x.spheres->error_mm() : 0.0) : x.coarse_error_mm; };
        live_error_mm_ = std::max(live_error_mm_, e(A) + e(B));
      }
}

double CollisionChecker::jaw_value(std::optional<double> jaw) const noexcept {
  const auto& g = model_->robot().gripper();
  if (!g || !jaw || !std::isfinite(*jaw)) return gripper_value_;
  return std::clamp(*jaw, g->min, g->max);
}

void CollisionChecker::place(std::span<const double> q, CheckerWorkspace& ws, double jaw) const noexcept {
  const CollisionModel& m = *model_;
  forward_kinematics(m.robot(), q, ws.fk);
  m.body_poses(ws.fk, jaw, ws.T_base_body);
  size_t k = 0;
  for (const CollisionLink& l : m.links())
    for (const CollisionBody& b : l.bodies) {
      ws.bound_center_mm[k] = ws.T_base_body[k] * b.bound_center_mm;
      if (b.kind == BodyKind::capsule) {
        const Eigen::Vector3d half = ws.T_base_body[k].linear().col(2) * (l.capsule_length_mm / 2);
        ws.segment_a_mm[k] = ws.T_base_body[k].translation() - half;
        ws.segment_b_mm[k] = ws.T_base_body[k].translation() + half;
      }
      ++k;
    }
}

bool CollisionChecker::body_hits_obstacle(int body, int obstacle, const CheckerWorkspace& ws) const noexcept {
  const Body& b = bodies_[static_cast<size_t>(body)];
  const Scene& s = objects_[static_cast<size_t>(obstacle)];
  const size_t k = static_cast<size_t>(body);
  const double pad = options_.padding_mm;
  if ((ws.bound_center_mm[k] - s.bound_center_mm).norm() > b.bound_radius_mm + pad + s.bound_radius_mm) return false;
  if (b.kind == BodyKind::capsule && options_.own_capsule_code) {
    const double r = b.capsule_radius_mm + pad;
    if (s.own_sphere) {
      const auto& o = std::get<SphereObstacle>(scene_[static_cast<size_t>(obstacle)].shape);
      return motion::capsule_sphere_clearance(ws.segment_a_mm[k], ws.segment_b_mm[k], r, {o.center_mm, o.radius_mm}) < 0;
    }
  }
  if (b.padded) return fcl_collide(b.padded.get(), ws.T_base_body[k], s.geometry.get(), s.T_base);
  if (pad <= 0) return fcl_collide(b.exact.get(), ws.T_base_body[k], s.geometry.get(), s.T_base);
  // A mesh link: grow the obstacle instead (a collision query, not a distance between BVHs).
  if (s.padded) return fcl_collide(b.exact.get(), ws.T_base_body[k], s.padded.get(), s.T_base);
  return fcl_closer_than(b.exact.get(), ws.T_base_body[k], s.geometry.get(), s.T_base, pad);
}

bool CollisionChecker::bodies_hit(int a, int b, const CheckerWorkspace& ws) const noexcept {
  const Body& A = bodies_[static_cast<size_t>(a)];
  const Body& B = bodies_[static_cast<size_t>(b)];
  const size_t ka = static_cast<size_t>(a), kb = static_cast<size_t>(b);
  const double pad = options_.padding_mm;
  if ((ws.bound_center_mm[ka] - ws.bound_center_mm[kb]).norm() > A.bound_radius_mm + B.bound_radius_mm + 2 * pad) return false;
  if (A.padded && B.padded) return fcl_collide(A.padded.get(), ws.T_base_body[ka], B.padded.get(), ws.T_base_body[kb]);
  if (pad <= 0) return fcl_collide(A.exact.get(), ws.T_base_body[ka], B.exact.get(), ws.T_base_body[kb]);
  // Mesh and primitive: the primitive grown by both paddings.
  if (A.padded2) return fcl_collide(A.padded2.get(), ws.T_base_body[ka], B.exact.get(), ws.T_base_body[kb]);
  if (B.padded2) return fcl_collide(A.exact.get(), ws.T_base_body[ka], B.padded2.get(), ws.T_base_body[kb]);
  // Two meshes: without padding. A distance between two BVHs near contact costs up to tens of
  // ms (the SO-101's 400k triangles), which would make planning on mesh arms crawl; the
  // planner's exact re-check at the finer step covers these pairs (docs/planning.md).
  return fcl_collide(A.exact.get(), ws.T_base_body[ka], B.exact.get(), ws.T_base_body[kb]);
}

bool CollisionChecker::is_valid(std::span<const double> q, CheckerWorkspace& ws, Invalidity* why) const noexcept {
  ++ws.checks;
  const RobotModel& robot = model_->robot();
  auto fail = [&](Invalidity::Kind kind, PairId pair, int joint) {
    if (why) *why = {kind, pair, joint};
    return false;
  };
  if (static_cast<int>(q.size()) != robot.dof()) return fail(Invalidity::Kind::bad_input, {}, -1);
  for (int j = 0; j < robot.dof(); ++j) {
    const double v = q[static_cast<size_t>(j)];
    const Joint& joint = robot.actuated_joint(j);
    if (!std::isfinite(v)) return fail(Invalidity::Kind::bad_input, {}, j);
    if (v < joint.min - 1e-9 || v > joint.max + 1e-9) return fail(Invalidity::Kind::joint_limit, {}, j);
  }
  place(q, ws);
  const int n_obstacles = static_cast<int>(objects_.size());
  for (int b = 0; b < static_cast<int>(bodies_.size()); ++b)
    for (int o = 0; o < n_obstacles; ++o)
      if (body_hits_obstacle(b, o, ws)) return fail(Invalidity::Kind::scene_collision, {bodies_[static_cast<size_t>(b)].link, -1, o}, -1);
  for (const auto& [la, lb] : model_->self_pairs())
    for (int a : link_bodies_[static_cast<size_t>(la)])
      for (int b : link_bodies_[static_cast<size_t>(lb)])
        if (bodies_hit(a, b, ws)) return fail(Invalidity::Kind::self_collision, {la, lb, -1}, -1);
  if (why) *why = {};
  return true;
}

Clearance CollisionChecker::distance(std::span<const double> q, CheckerWorkspace& ws) const noexcept { return distance(q, ws, false, gripper_value_); }

Clearance CollisionChecker::live_distance(std::span<const double> q, CheckerWorkspace& ws, std::optional<double> jaw) const noexcept {
  if (options_.own_live_code) return own_live_distance(q, ws, jaw_value(jaw));
  return distance(q, ws, true, jaw_value(jaw));
}

live::Core CollisionChecker::body_core(int body, const CheckerWorkspace& ws) const noexcept {
  const Body& b = bodies_[static_cast<size_t>(body)];
  const size_t k = static_cast<size_t>(body);
  live::Core c;
  switch (b.kind) {
    case BodyKind::capsule:
      c.kind = live::Core::Kind::segment;
      c.a_mm = ws.segment_a_mm[k];
      c.b_mm = ws.segment_b_mm[k];
      c.radius_mm = b.capsule_radius_mm;
      break;
    case BodyKind::sphere:
      c.kind = live::Core::Kind::point;
      c.a_mm = ws.T_base_body[k].translation();
      c.radius_mm = b.radius_mm;
      break;
    case BodyKind::box:
    case BodyKind::cylinder:
      c.kind = b.kind == BodyKind::box ? live::Core::Kind::box : live::Core::Kind::cylinder;
      c.T_base = ws.T_base_body[k];
      c.half_mm = b.half_mm;
      break;
    case BodyKind::mesh: break;  // measured through its spheres
  }
  return c;
}

Clearance CollisionChecker::own_live_distance(std::span<const double> q, CheckerWorkspace& ws, double jaw) const noexcept {
  Clearance best;
  if (static_cast<int>(q.size()) != model_->robot().dof()) return best;
  place(q, ws, jaw);
  // Every pair writes into `r` only when closer than the best so far (r.distance_mm); `pair`
  // follows it.
  live::Result r;
  PairId pair;
  // One side each: a primitive (core) or a sphere cover (tree, posed by T). Witness a on `x`.
  struct Side {
    const live::SphereTree* tree;
    const Eigen::Isometry3d* T;
    live::Core core;
  };
  const auto measure = [&](const Side& x, const Side& y, PairId id) {
    live::Result t;
    t.distance_mm = r.distance_mm;
    bool closer = false;
    if (x.tree && y.tree) {
      closer = x.tree->distance(*x.T, *y.tree, *y.T, t);
    } else if (x.tree) {
      closer = x.tree->distance(*x.T, y.core, t);
    } else if (y.tree) {
      closer = y.tree->distance(*y.T, x.core, t);
      std::swap(t.point_a_mm, t.point_b_mm);
    } else {
      live::core_distance(x.core, y.core, t);
      closer = t.distance_mm < r.distance_mm;
    }
    if (!closer) return;
    r = t;
    pair = id;
  };
  const auto body_side = [&](int b) {
    const Body& body = bodies_[static_cast<size_t>(b)];
    return Side{body.spheres.get(), &ws.T_base_body[static_cast<size_t>(b)], body.spheres ? live::Core{} : body_core(b, ws)};
  };
  // A cover's spheres reach up to a diameter past the surface (a centre within a radius of it),
  // so past the body's bounding sphere by as much.
  const auto slack = [](const Side& s) { return s.tree ? s.tree->error_mm() : 0.0; };
  for (int b = 0; b < static_cast<int>(bodies_.size()) && !r.contact; ++b) {
    const Body& body = bodies_[static_cast<size_t>(b)];
    const size_t k = static_cast<size_t>(b);
    // A link no joint moves keeps its distance to the scene (see distance()).
    if (model_->links()[static_cast<size_t>(body.link)].depth == 0) continue;
    const Side x = body_side(b);
    for (int o = 0; o < static_cast<int>(objects_.size()) && !r.contact; ++o) {
      const Scene& s = objects_[static_cast<size_t>(o)];
      const Side y{s.spheres.get(), &s.T_base, s.core};
      const double lower = (ws.bound_center_mm[k] - s.bound_center_mm).norm() - body.bound_radius_mm - s.bound_radius_mm - slack(x) - slack(y);
      if (lower >= r.distance_mm) continue;
      measure(x, y, {body.link, -1, o});
    }
  }
  for (const auto& [la, lb] : model_->self_pairs())
    for (int a : link_bodies_[static_cast<size_t>(la)])
      for (int b : link_bodies_[static_cast<size_t>(lb)]) {
        if (r.contact) break;
        const size_t ka = static_cast<size_t>(a), kb = static_cast<size_t>(b);
        const Body &A = bodies_[ka], &B = bodies_[kb];
        const Side x = body_side(a), y = body_side(b);
        const double lower = (ws.bound_center_mm[ka] - ws.bound_center_mm[kb]).norm() - A.bound_radius_mm - B.bound_radius_mm - slack(x) - slack(y);
        if (lower >= r.distance_mm) continue;
        measure(x, y, {la, lb, -1});
      }
  if (!pair.valid()) return best;
  best.distance_mm = r.contact ? 0.0 : r.distance_mm;
  best.contact = r.contact;
  best.pair = pair;
  best.point_a_mm = r.point_a_mm;
  best.point_b_mm = r.point_b_mm;
  return best;
}

Clearance CollisionChecker::distance(std::span<const double> q, CheckerWorkspace& ws, bool live, double jaw) const noexcept {
  Clearance best;
  if (static_cast<int>(q.size()) != model_->robot().dof()) return best;
  place(q, ws, jaw);
  fcl::DistanceRequestd request(true);  // with the nearest points (base frame: both shapes are posed in it)
  // FCL's own GJK for the live query: the libccd wrapper news two objects for every shape pair
  // and mesh triangle it measures (measured: ~7x fewer allocations a query on the thesis arm,
  // ~57x on the SO-101; still not none, see docs/planning.md).
  if (live) request.gjk_solver_type = fcl::GST_INDEP;
  // `error`: how much closer the true surfaces may be than the ones measured (live queries on
  // the coarse meshes); the reported distance is the measured one minus it, at least 0.
  // FCL 0.7's sphere-triangle distance (the mesh-vs-sphere leaf) leaves the distance unset when
  // the sphere meets the triangle's plane region and returns its points in the two objects' own
  // frames: a sphere measured against a mesh goes through GJK as an equal ellipsoid instead
  // (`against_mesh`), which answers in the base frame like every other pair
  // (tests/unit/planning/live_distance_test.cpp checks every pair's points and distance).
  auto consider = [&](const Geometry* ga, const Eigen::Isometry3d& Ta, const Geometry* gb, const Eigen::Isometry3d& Tb, double lower_bound,
                      PairId pair, double error) {
    if (best.contact || lower_bound - error >= best.distance_mm) return;  // cannot be closer than what is known
    fcl::DistanceResultd result;
    const double d = fcl::distance(ga, Ta, gb, Tb, request, result) - error;
    if (d > 0 && d >= best.distance_mm) return;
    best.pair = pair;
    if (d > 0) {
      best.distance_mm = d;
      best.point_a_mm = result.nearest_points[0];
      best.point_b_mm = result.nearest_points[1];
      return;
    }
    // In contact (or, on coarse meshes, possibly): a contact point of the two for both witnesses.
    best.distance_mm = 0;
    best.contact = true;
    fcl::CollisionRequestd creq(1, true);
    fcl::CollisionResultd cres;
    fcl::collide(ga, Ta, gb, Tb, creq, cres);
    if (cres.numContacts() > 0) best.point_a_mm = best.point_b_mm = cres.getContact(0).pos;
    else best.point_a_mm = best.point_b_mm = (result.nearest_points[0] + result.nearest_points[1]) / 2;
  };
  // The geometry a query measures: live queries take the coarse copy of a mesh.
  const auto geometry = [&](const Body& b, bool other_is_mesh) {
    if (other_is_mesh && b.against_mesh) return b.against_mesh.get();
    return live && b.coarse ? b.coarse.get() : b.exact.get();
  };
  const auto scene_geometry = [&](const Scene& o, bool body_is_mesh) { return body_is_mesh && o.against_mesh ? o.against_mesh.get() : o.geometry.get(); };
  const auto is_mesh = [](const Geometry* g) { return g->getObjectType() == fcl::OT_BVH; };
  const auto error = [&](const Body& b) { return live && b.coarse ? b.coarse_error_mm : 0.0; };
  for (int b = 0; b < static_cast<int>(bodies_.size()); ++b) {
    const Body& body = bodies_[static_cast<size_t>(b)];
    const size_t k = static_cast<size_t>(b);
    // A link no joint moves keeps its distance to the scene: the live query (which is about
    // what motion changes) leaves it out; the base on a table would cost most of the query.
    if (live && model_->links()[static_cast<size_t>(body.link)].depth == 0) continue;
    for (int o = 0; o < static_cast<int>(objects_.size()); ++o) {
      const Scene& s = objects_[static_cast<size_t>(o)];
      const double lower = (ws.bound_center_mm[k] - s.bound_center_mm).norm() - body.bound_radius_mm - s.bound_radius_mm;
      consider(geometry(body, is_mesh(s.geometry.get())), ws.T_base_body[k], scene_geometry(s, body.kind == BodyKind::mesh), s.T_base, lower,
               {body.link, -1, o}, error(body));
    }
  }
  for (const auto& [la, lb] : model_->self_pairs())
    for (int a : link_bodies_[static_cast<size_t>(la)])
      for (int b : link_bodies_[static_cast<size_t>(lb)]) {
        const size_t ka = static_cast<size_t>(a), kb = static_cast<size_t>(b);
        const Body &A = bodies_[ka], &B = bodies_[kb];
        const double lower = (ws.bound_center_mm[ka] - ws.bound_center_mm[kb]).norm() - A.bound_radius_mm - B.bound_radius_mm;
        if (live && A.kind == BodyKind::mesh && B.kind == BodyKind::mesh) {
          // Contact only (a BVH-to-BVH distance takes milliseconds even on the coarse meshes).
          if (best.contact || lower > 0) continue;
          fcl::CollisionRequestd creq(1, true);
          fcl::CollisionResultd cres;
          fcl::collide(A.exact.get(), ws.T_base_body[ka], B.exact.get(), ws.T_base_body[kb], creq, cres);
          if (cres.numContacts() == 0) continue;
          best = Clearance{};
          best.distance_mm = 0;
          best.contact = true;
          best.pair = {la, lb, -1};
          best.point_a_mm = best.point_b_mm = cres.getContact(0).pos;
          continue;
        }
        consider(geometry(A, B.kind == BodyKind::mesh), ws.T_base_body[ka], geometry(B, A.kind == BodyKind::mesh), ws.T_base_body[kb], lower,
                 {la, lb, -1}, error(A) + error(B));
      }
  return best;
}

std::string CollisionChecker::link_label(int link) const {
  if (link < 0 || link >= static_cast<int>(model_->links().size())) return fmt::format("link #{}", link);
  return fmt::format("link '{}'", model_->links()[static_cast<size_t>(link)].name);
}

std::string CollisionChecker::describe(const PairId& pair) const {
  if (!pair.valid()) return "nothing";
  if (pair.self()) return fmt::format("{} and {}", link_label(pair.link_a), link_label(pair.link_b));
  const size_t o = static_cast<size_t>(pair.obstacle);
  return fmt::format("{} and {}", link_label(pair.link_a), o < scene_.size() ? obstacle_label(scene_[o], o) : fmt::format("obstacle #{}", o));
}

std::string CollisionChecker::describe(const Invalidity& why, std::span<const double> q) const {
  const RobotModel& robot = model_->robot();
  switch (why.kind) {
    case Invalidity::Kind::none: return "valid";
    case Invalidity::Kind::bad_input:
      if (why.joint < 0) return fmt::format("expected {} finite joint values, got {}", robot.dof(), q.size());
      return fmt::format("joint {} ({}) is not a finite number", why.joint, robot.actuated_joint(why.joint).name);
    case Invalidity::Kind::joint_limit: {
      const Joint& j = robot.actuated_joint(why.joint);
      const double v = static_cast<size_t>(why.joint) < q.size() ? q[static_cast<size_t>(why.joint)] : NAN;
      return fmt::format("joint {} ({}) at {:.4f} is outside its limits [{:.4f}, {:.4f}]", why.joint, j.name, v, j.min, j.max);
    }
    case Invalidity::Kind::self_collision: return "self-collision: " + describe(why.pair);
    case Invalidity::Kind::scene_collision: return "collision: " + describe(why.pair);
  }
  return "?";
}

}  // namespace telearm::planning
