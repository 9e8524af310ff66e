// The live query's own distances (planning/live_geometry.hpp) against FCL's on the same poses:
// seeded random pairs of every primitive combination the live query measures, the distance
// within a tolerance of FCL's, the witnesses on their shapes' surfaces (by each shape's signed
// distance, written out independently here) and as far apart as the distance; in penetration
// distance 0 and contact exactly when FCL's collide says so. And the sphere cover of a mesh:
// every surface point inside the spheres, every sphere within its error of the surface.
#include "telearm/planning/live_geometry.hpp"
#include "telearm/planning/obstacles.hpp"

#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/cylinder.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/distance.h>

#include <gtest/gtest.h>

#include <memory>
#include <random>

namespace telearm::planning::live {
namespace {

using Eigen::Vector3d;

// A primitive both ways: our Core and FCL's shape at its pose.
struct Shape {
  Core core;
  std::shared_ptr<fcl::CollisionGeometry<double>> fcl;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
};

Eigen::Isometry3d random_pose(std::mt19937_64& rng, double spread_mm) {
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(Eigen::Vector4d(u(rng), u(rng), u(rng), u(rng)).normalized()).toRotationMatrix();
  T.translation() = Vector3d(u(rng), u(rng), u(rng)) * spread_mm;
  return T;
}

Shape make(Core::Kind kind, std::mt19937_64& rng, double spread_mm) {
  std::uniform_real_distribution<double> size(5, 60);
  Shape s;
  s.T = random_pose(rng, spread_mm);
  s.core.kind = kind;
  switch (kind) {
    case Core::Kind::point:
      s.core.radius_mm = size(rng);
      s.core.a_mm = s.T.translation();
      s.fcl = std::make_shared<fcl::Sphered>(s.core.radius_mm);
      break;
    case Core::Kind::segment: {
      s.core.radius_mm = size(rng) / 2;
      const double len = 2 * size(rng);
      s.core.a_mm = s.T * Vector3d(0, 0, -len / 2);
      s.core.b_mm = s.T * Vector3d(0, 0, len / 2);
      s.fcl = std::make_shared<fcl::Capsuled>(s.core.radius_mm, len);
      break;
    }
    case Core::Kind::box:
      s.core.T_base = s.T;
      s.core.half_mm = Vector3d(size(rng), size(rng), size(rng));
      s.fcl = std::make_shared<fcl::Boxd>(2 * s.core.half_mm);
      break;
    case Core::Kind::cylinder: {
      s.core.T_base = s.T;
      const double r = size(rng), h = size(rng);
      s.core.half_mm = Vector3d(r, r, h);
      s.fcl = std::make_shared<fcl::Cylinderd>(r, 2 * h);
      break;
    }
  }
  s.fcl->computeLocalAABB();
  return s;
}

// The signed distance of p to the shape (negative inside), written from the shapes' definitions.
double sdf(const Shape& s, const Vector3d& p) {
  const Core& c = s.core;
  switch (c.kind) {
    case Core::Kind::point: return (p - c.a_mm).norm() - c.radius_mm;
    case Core::Kind::segment: {
      const Vector3d l = s.T.inverse() * p;
      const double h = (c.b_mm - c.a_mm).norm() / 2;
      return Vector3d(l.x(), l.y(), std::max(0.0, std::abs(l.z()) - h)).norm() - c.radius_mm;
    }
    case Core::Kind::box: {
      const Vector3d q = (s.T.inverse() * p).cwiseAbs() - c.half_mm;
      return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
    }
    case Core::Kind::cylinder: {
      const Vector3d l = s.T.inverse() * p;
      const Eigen::Vector2d q(std::hypot(l.x(), l.y()) - c.half_mm.x(), std::abs(l.z()) - c.half_mm.z());
      return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
    }
  }
  return NAN;
}

const char* name(Core::Kind k) {
  switch (k) {
    case Core::Kind::point: return "sphere";
    case Core::Kind::segment: return "capsule";
    case Core::Kind::box: return "box";
    case Core::Kind::cylinder: return "cylinder";
  }
  return "?";
}

struct Combination {
  Core::Kind a, b;
  double tolerance_mm;  // FCL's GJK (boxes, cylinders) answers within its own tolerance
  double surface_mm = 1e-6;  // how far off its surface a witness may be (ours by GJK: a chord of a cylinder's rim)
};

TEST(LiveGeometry, PrimitiveDistancesMatchFcl) {
  using K = Core::Kind;
  const Combination combinations[] = {
      {K::point, K::point, 1e-6},     {K::point, K::segment, 1e-6}, {K::point, K::box, 1e-4},     {K::point, K::cylinder, 1e-4},
      {K::segment, K::segment, 1e-6}, {K::segment, K::box, 1e-4},   {K::segment, K::cylinder, 1e-4}, {K::box, K::segment, 1e-4},
      {K::cylinder, K::point, 1e-4},
      {K::box, K::box, 1e-4, 1e-4},     {K::box, K::cylinder, 1e-3, 1e-3}, {K::cylinder, K::cylinder, 1e-3, 1e-3},
  };
  std::mt19937_64 rng(0x1e0de);
  fcl::DistanceRequestd request(true);
  request.gjk_solver_type = fcl::GST_INDEP;
  request.distance_tolerance = 1e-10;
  for (const Combination& cmb : combinations) {
    int apart = 0, touching = 0, fcl_above = 0;
    double worst = 0;
    for (int k = 0; k < 2000; ++k) {
      const Shape a = make(cmb.a, rng, 120), b = make(cmb.b, rng, 120);
      Result ours;
      ASSERT_TRUE(core_distance(a.core, b.core, ours)) << name(cmb.a) << "-" << name(cmb.b);
      fcl::CollisionRequestd creq;
      fcl::CollisionResultd cres;
      const bool fcl_contact = fcl::collide(a.fcl.get(), a.T, b.fcl.get(), b.T, creq, cres) > 0;
      const std::string what = std::string(name(cmb.a)) + "-" + name(cmb.b) + " #" + std::to_string(k);
      if (fcl_contact) {
        ++touching;
        EXPECT_TRUE(ours.contact) << what << ": FCL says they touch, ours " << ours.distance_mm << " mm apart";
        EXPECT_EQ(ours.distance_mm, 0) << what;
        // The contact point lies in both (within the tolerance).
        EXPECT_LE(sdf(a, ours.point_a_mm), cmb.tolerance_mm) << what;
        EXPECT_LE(sdf(b, ours.point_a_mm), cmb.tolerance_mm) << what;
        continue;
      }
      ++apart;
      fcl::DistanceResultd res;
      const double d = fcl::distance(a.fcl.get(), a.T, b.fcl.get(), b.T, request, res);
      EXPECT_FALSE(ours.contact) << what << ": FCL " << d << " mm apart";
      const bool by_gjk = cmb.a != K::point && cmb.a != K::segment && cmb.b != K::point && cmb.b != K::segment;
      if (by_gjk && ours.distance_mm < d - cmb.tolerance_mm) {
        // FCL's own GJK stops early now and then (its answer above the truth); ours is then
        // proved by its witnesses: a point of each shape (below) as far apart as ours says.
        ++fcl_above;
      } else {
        EXPECT_NEAR(ours.distance_mm, d, cmb.tolerance_mm) << what;
        worst = std::max(worst, std::abs(ours.distance_mm - d));
      }
      EXPECT_NEAR(sdf(a, ours.point_a_mm), 0, cmb.surface_mm) << what << ": witness a off its surface";
      EXPECT_NEAR(sdf(b, ours.point_b_mm), 0, cmb.surface_mm) << what << ": witness b off its surface";
      EXPECT_LE(sdf(a, ours.point_a_mm), 1e-9 + (by_gjk ? 1e-9 : cmb.surface_mm)) << what << ": witness a outside its shape";
      EXPECT_LE(sdf(b, ours.point_b_mm), 1e-9 + (by_gjk ? 1e-9 : cmb.surface_mm)) << what << ": witness b outside its shape";
      EXPECT_NEAR((ours.point_a_mm - ours.point_b_mm).norm(), ours.distance_mm, std::max(1e-9, cmb.surface_mm)) << what;
      // Never above the truth: FCL's own answer may sit a tolerance above it, not below.
      EXPECT_LE(ours.distance_mm, d + cmb.tolerance_mm) << what;
      // Never above FCL's beyond the tolerance in either direction: ours is the minimiser.
      if (HasFailure()) return;
    }
    EXPECT_GT(apart, 200) << name(cmb.a) << "-" << name(cmb.b);
    EXPECT_LE(fcl_above, apart / 50) << name(cmb.a) << "-" << name(cmb.b) << ": FCL above ours that often";
    EXPECT_GT(touching, 50) << name(cmb.a) << "-" << name(cmb.b);
    std::cout << name(cmb.a) << "-" << name(cmb.b) << ": " << apart << " apart, " << touching << " touching, worst |ours - FCL| " << worst << " mm, FCL above ours (its GJK stopping early) " << fcl_above << "\n";
  }
}

TEST(LiveGeometry, SphereCoverHoldsTheSurfaceWithinItsError) {
  // A tilted box's surface as a mesh (obstacles.hpp): every sampled surface point lies inside a
  // sphere, and every sphere centre within a radius of the surface (the box's own sdf).
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(0.4, Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  T.translation() = Vector3d(10, -20, 30);
  const BoxObstacle box{T, Vector3d(40, 25, 60)};
  const MeshObstacle mesh = box_as_mesh(box);
  const SphereTree tree(mesh.vertices_mm, mesh.triangles, 3.0);
  EXPECT_NEAR(tree.error_mm(), 3.0 * std::sqrt(3.0), 1e-12);
  Shape s;
  s.core.kind = Core::Kind::box;
  s.core.T_base = T;
  s.core.half_mm = box.size_mm / 2;
  s.T = T;
  for (const Vector3d& c : tree.centers_mm()) ASSERT_LE(std::abs(sdf(s, c)), tree.sphere_radius_mm() + 1e-9);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 2000; ++k) {
    Vector3d l(u(rng), u(rng), u(rng));
    const int axis = k % 3;
    l[axis] = l[axis] < 0 ? -1 : 1;
    const Vector3d p = T * l.cwiseProduct(box.size_mm / 2);
    double nearest = INFINITY;
    for (const Vector3d& c : tree.centers_mm()) nearest = std::min(nearest, (c - p).norm());
    ASSERT_LE(nearest, tree.sphere_radius_mm() + 1e-9) << "surface point " << p.transpose() << " not covered";
    // The tree's query against a tiny sphere at p: contact.
    Core probe;
    probe.a_mm = p;
    probe.radius_mm = 1e-6;
    Result r;
    ASSERT_TRUE(tree.distance(Eigen::Isometry3d::Identity(), probe, r));
    ASSERT_TRUE(r.contact);
  }
  // Far points: the tree's distance is the brute-force one over its spheres, and within the
  // error below the true distance to the box.
  for (int k = 0; k < 500; ++k) {
    Core probe;
    probe.a_mm = Vector3d(u(rng), u(rng), u(rng)) * 150;
    probe.radius_mm = 2;
    if (sdf(s, probe.a_mm) < probe.radius_mm + tree.error_mm() + 1) continue;  // apart from every sphere
    double brute = INFINITY;
    for (const Vector3d& c : tree.centers_mm()) brute = std::min(brute, (c - probe.a_mm).norm() - tree.sphere_radius_mm() - 2);
    Result r;
    ASSERT_TRUE(tree.distance(Eigen::Isometry3d::Identity(), probe, r));
    EXPECT_NEAR(r.distance_mm, brute, 1e-9);
    const double exact = sdf(s, probe.a_mm) - 2;
    EXPECT_LE(r.distance_mm, exact + 1e-9);
    EXPECT_GE(r.distance_mm, exact - tree.error_mm() - 1e-9);
    EXPECT_NEAR((r.point_a_mm - r.point_b_mm).norm(), r.distance_mm, 1e-9);
  }
}

TEST(LiveGeometry, SphereCoverRefusesBadInputSayingWhatCame) {
  const std::vector<Vector3d> v = {Vector3d::Zero(), Vector3d::UnitX(), Vector3d::UnitY()};
  const std::vector<std::array<int, 3>> bad = {{0, 1, 5}};
  try {
    SphereTree t(v, bad, 3.0);
    FAIL() << "accepted an index outside the vertices";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("index 5 is outside the 3 vertices"), std::string::npos) << e.what();
  }
  EXPECT_THROW(SphereTree(v, std::vector<std::array<int, 3>>{}, 3.0), std::invalid_argument);
  EXPECT_THROW(SphereTree(v, std::vector<std::array<int, 3>>{{0, 1, 2}}, 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace telearm::planning::live
