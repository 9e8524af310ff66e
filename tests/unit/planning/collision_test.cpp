// Collision geometry and the checker: the thesis arm's capsules and ACM, our capsule clearance
// code against FCL's distance on seeded random cases, the checker's two paths (ours, FCL) agreeing,
// witness points against the closed form, a box as a triangle mesh behaving as the box, the
// SO-101's STL meshes, and the clear messages for bad input.
#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/motion/fixtures.hpp"
#include "telearm/planning/collision_checker.hpp"

#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/capsule.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/distance.h>

#include <gtest/gtest.h>

#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <random>

namespace telearm::planning {
namespace {


Eigen::Vector3d random_vec(std::mt19937_64& rng, double scale) {
  std::normal_distribution<double> n(0, 1);
  return scale * Eigen::Vector3d(n(rng), n(rng), n(rng));
}

Eigen::VectorXd random_q(const RobotModel& m, std::mt19937_64& rng) {
  Eigen::VectorXd q(m.dof());
  for (int j = 0; j < m.dof(); ++j) q[j] = std::uniform_real_distribution<double>(m.actuated_joint(j).min, m.actuated_joint(j).max)(rng);
  return q;
}

int link_index(const CollisionModel& m, const std::string& name) {
  for (size_t i = 0; i < m.links().size(); ++i)
    if (m.links()[i].name == name) return static_cast<int>(i);
  return -1;
}

// Brute force: the closest approach of two segments, sampled finely (the test's own geometry).
double segment_gap(const Eigen::Vector3d& a0, const Eigen::Vector3d& a1, const Eigen::Vector3d& b0, const Eigen::Vector3d& b1) {
  double best = INFINITY;
  for (int i = 0; i <= 400; ++i) best = std::min(best, motion::point_segment_distance(a0 + (a1 - a0) * (i / 400.0), b0, b1));
  return best;
}

TEST(CollisionModel, ThesisArmHasTheEnginesCapsulesAndASweptAcm) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  ASSERT_TRUE(m->capsules());
  ASSERT_EQ(m->links().size(), 3u) << "upper arm, forearm, hand (the zero-length wrist rows have no capsule)";
  EXPECT_EQ(m->links()[0].name, "shoulder");
  EXPECT_EQ(m->links()[1].name, "elbow");
  EXPECT_EQ(m->links()[2].name, "tool_roll");
  EXPECT_NEAR(m->links()[0].capsule_length_mm, ThesisArmDimensions::a2_mm, 1e-9);
  EXPECT_NEAR(m->links()[1].capsule_length_mm, ThesisArmDimensions::a3_mm, 1e-9);
  EXPECT_NEAR(m->links()[2].capsule_length_mm, ThesisArmDimensions::d6_mm, 1e-9);
  EXPECT_EQ(m->links()[0].capsule_radius_mm, 15);
  EXPECT_EQ(m->acm().rule(0, 1), PairRule::adjacent);
  EXPECT_EQ(m->acm().rule(1, 2), PairRule::adjacent);
  // The hand folds back onto the upper arm at some configurations: the sweep must see it.
  EXPECT_EQ(m->acm().rule(0, 2), PairRule::checked);
  ASSERT_EQ(m->self_pairs().size(), 1u);

  // The capsules sit on the frames the engine uses (TeleopServo's link clearance).
  const RobotModel& robot = m->robot();
  FkWorkspace fk(robot);
  std::vector<Eigen::Isometry3d> T(static_cast<size_t>(m->bodies()));
  std::mt19937_64 rng(151);
  for (int k = 0; k < 50; ++k) {
    const Eigen::VectorXd q = random_q(robot, rng);
    forward_kinematics(robot, as_span(q), fk);
    m->body_poses(fk, 0, T);
    const Eigen::Vector3d wrist = fk.T_base_link[3].translation(), tool = fk.T_base_tool.translation();
    EXPECT_LT((T[2].translation() - (wrist + tool) / 2).norm(), 1e-9);
    EXPECT_LT((T[2].linear().col(2) - (tool - wrist).normalized()).norm(), 1e-9);
  }
}

TEST(CollisionModel, AcmIsCachedByModelContentNotName) {
  const auto a = CollisionModel::build(thesis_5dof_model());
  const auto b = CollisionModel::build(thesis_5dof_model());
  EXPECT_EQ(a->key(), b->key());
  EXPECT_EQ(b->acm_seconds(), 0) << "the second build takes the cached ACM";
  CollisionModelOptions thick;
  thick.link_radius_mm = 30;
  const auto c = CollisionModel::build(thesis_5dof_model(), thick);
  EXPECT_NE(c->key(), a->key()) << "another radius is another key";
  EXPECT_NE(CollisionModel::build(thesis_6dof_model())->key(), a->key());
}

TEST(CollisionModel, SelfCollisionOfTheFoldedArmIsSeen) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  const CollisionChecker checker(m, {});
  CheckerWorkspace ws(checker);
  const int upper = link_index(*m, "shoulder"), hand = link_index(*m, "tool_roll");
  std::mt19937_64 rng(152);
  int self_hits = 0;
  for (int k = 0; k < 3000; ++k) {
    const Eigen::VectorXd q = random_q(m->robot(), rng);
    Invalidity why;
    const bool valid = checker.is_valid(as_span(q), ws, &why);
    // Independently: the upper arm and the hand segments closer than two radii.
    FkWorkspace& fk = ws.fk;
    const double gap = segment_gap(fk.T_base_link[1].translation(), fk.T_base_link[2].translation(), fk.T_base_link[5].translation(),
                                   fk.T_base_tool.translation());
    if (std::abs(gap - 30) < 0.05) continue;  // too close to the surface for the sampled reference
    ASSERT_EQ(valid, gap > 30) << "gap " << gap << " mm, q " << q.transpose();
    if (!valid) {
      ++self_hits;
      EXPECT_EQ(why.kind, Invalidity::Kind::self_collision);
      EXPECT_EQ(why.pair.link_a, upper);
      EXPECT_EQ(why.pair.link_b, hand);
      EXPECT_EQ(checker.describe(why, as_span(q)), "self-collision: link 'shoulder' and link 'tool_roll'");
    }
  }
  EXPECT_GT(self_hits, 10) << "the sweep has folded configurations";
}

TEST(CapsuleCode, MatchesFclDistanceOnSeededRandomCases) {
  std::mt19937_64 rng(153);
  std::uniform_real_distribution<double> u(0, 1);
  const fcl::DistanceRequestd request(true);
  int apart = 0, overlapping = 0;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d a = random_vec(rng, 60), b = random_vec(rng, 60);
    const double r = 5 + 20 * u(rng);
    if ((b - a).norm() < 1) continue;
    const fcl::Capsuled capsule(r, (b - a).norm());
    Eigen::Isometry3d Tc = Eigen::Isometry3d::Identity();
    Tc.linear() = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), b - a).toRotationMatrix();
    Tc.translation() = (a + b) / 2;
    // Sphere.
    const motion::KeepOutSphere s{random_vec(rng, 80), 5 + 40 * u(rng)};
    const double ours_s = motion::capsule_sphere_clearance(a, b, r, s);
    const fcl::Sphered sphere(s.radius);
    Eigen::Isometry3d Ts = Eigen::Isometry3d::Identity();
    Ts.translation() = s.center;
    fcl::DistanceResultd rs;
    const double fcl_s = fcl::distance(&capsule, Tc, &sphere, Ts, request, rs);
    if (ours_s > 1e-6) {
      ++apart;
      ASSERT_NEAR(fcl_s, ours_s, 1e-6 * std::max(1.0, ours_s)) << "k " << k;
    } else if (ours_s < -1e-6) {
      ++overlapping;
      ASSERT_LE(fcl_s, 1e-9) << "FCL must see the overlap too, k " << k;
    }
    // Axis-aligned box.
    const Eigen::Vector3d c = random_vec(rng, 60), half(5 + 40 * u(rng), 5 + 40 * u(rng), 5 + 40 * u(rng));
    const motion::KeepOutBox kb{c - half, c + half};
    const double ours_b = motion::capsule_box_clearance(a, b, r, kb);
    const fcl::Boxd box(2 * half);
    Eigen::Isometry3d Tb = Eigen::Isometry3d::Identity();
    Tb.translation() = c;
    fcl::DistanceResultd rb;
    const double fcl_b = fcl::distance(&capsule, Tc, &box, Tb, request, rb);
    if (ours_b > 1e-3) {
      ++apart;
      ASSERT_NEAR(fcl_b, ours_b, 1e-3 * std::max(1.0, ours_b)) << "k " << k;  // GJK's tolerance
    } else if (ours_b < -1e-3) {
      ++overlapping;
      ASSERT_LE(fcl_b, 1e-6) << "FCL must see the overlap too, k " << k;
    }
  }
  EXPECT_GT(apart, 1000);
  EXPECT_GT(overlapping, 300);
}

std::vector<Obstacle> random_primitives(std::mt19937_64& rng, int n) {
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Obstacle> scene;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d c(-300 + 600 * u(rng), -300 + 600 * u(rng), -100 + 450 * u(rng));
    if (i % 2 == 0) scene.push_back({"", SphereObstacle{c, 15 + 45 * u(rng)}});
    else {
      const Eigen::Vector3d half(10 + 40 * u(rng), 10 + 40 * u(rng), 10 + 40 * u(rng));
      scene.push_back({"", box_between(c - half, c + half)});
    }
  }
  return scene;
}

TEST(CollisionChecker, OwnCapsuleCodeAndFclAgree) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  std::mt19937_64 rng(154);
  int invalid = 0, total = 0;
  for (int s = 0; s < 20; ++s) {
    const auto scene = random_primitives(rng, 8);
    CheckerOptions fcl_only;
    fcl_only.own_capsule_code = false;
    const CollisionChecker ours(m, scene), theirs(m, scene, fcl_only);
    CheckerWorkspace wo(ours), wt(theirs);
    for (int k = 0; k < 500; ++k) {
      const Eigen::VectorXd q = random_q(m->robot(), rng);
      const bool a = ours.is_valid(as_span(q), wo);
      if (a != theirs.is_valid(as_span(q), wt)) {
        // Only a grazing contact may differ (GJK's tolerance): then the distance is ~0.
        ASSERT_LT(theirs.distance(as_span(q), wt).distance_mm, 1e-3) << "scene " << s << " q " << q.transpose();
      }
      invalid += !a;
      ++total;
    }
  }
  EXPECT_GT(invalid, total / 10) << "the scenes are not empty";
  EXPECT_LT(invalid, total * 9 / 10);
}

TEST(CollisionChecker, DistanceAndWitnessPointsMatchTheClosedForm) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  std::mt19937_64 rng(155);
  int checked = 0;
  for (int k = 0; k < 3000; ++k) {
    const motion::KeepOutSphere s{random_vec(rng, 200), 30};
    const CollisionChecker checker(m, {{"ball", SphereObstacle{s.center, s.radius}}});
    CheckerWorkspace ws(checker);
    const Eigen::VectorXd q = random_q(m->robot(), rng);
    if (!checker.is_valid(as_span(q), ws)) continue;  // self-collision or contact: not this test
    const Clearance c = checker.distance(as_span(q), ws);
    // Our own: every capsule against the sphere, and the one self pair by sampling.
    double best = INFINITY, second = INFINITY;
    int best_link = -1;
    Eigen::Vector3d on_segment;
    for (size_t b = 0; b < m->links().size(); ++b) {
      const double d = motion::capsule_sphere_clearance(ws.segment_a_mm[b], ws.segment_b_mm[b], 15, s);
      if (d < best) {
        second = best;
        best = d;
        best_link = static_cast<int>(b);
        const Eigen::Vector3d ab = ws.segment_b_mm[b] - ws.segment_a_mm[b];
        const double t = std::clamp((s.center - ws.segment_a_mm[b]).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
        on_segment = ws.segment_a_mm[b] + t * ab;
      } else {
        second = std::min(second, d);
      }
    }
    if (second < best + 1e-3) continue;  // two links equally close (at the joint they share)
    const double self = segment_gap(ws.segment_a_mm[0], ws.segment_b_mm[0], ws.segment_a_mm[2], ws.segment_b_mm[2]) - 30;
    if (self < best + 1) continue;  // the self pair is (nearly) the closest: compared elsewhere
    ++checked;
    ASSERT_FALSE(c.contact);
    ASSERT_NEAR(c.distance_mm, best, 1e-6);
    ASSERT_EQ(c.pair.link_a, best_link);
    ASSERT_EQ(c.pair.obstacle, 0);
    const Eigen::Vector3d dir = (s.center - on_segment).normalized();
    EXPECT_LT((c.point_a_mm - (on_segment + 15 * dir)).norm(), 1e-4) << "witness on the capsule";
    EXPECT_LT((c.point_b_mm - (s.center - 30 * dir)).norm(), 1e-4) << "witness on the sphere";
    EXPECT_EQ(checker.describe(c.pair), "link '" + m->links()[static_cast<size_t>(best_link)].name + "' and obstacle 'ball'");
  }
  EXPECT_GT(checked, 100);
}

TEST(CollisionChecker, PaddingKeepsThatMuchClearance) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  std::mt19937_64 rng(156);
  const auto scene = random_primitives(rng, 8);
  CheckerOptions pad10;
  pad10.padding_mm = 10;
  const CollisionChecker exact(m, scene), padded(m, scene, pad10);
  CheckerWorkspace we(exact), wp(padded);
  int differ = 0;
  for (int k = 0; k < 3000; ++k) {
    const Eigen::VectorXd q = random_q(m->robot(), rng);
    if (!padded.is_valid(as_span(q), wp)) {
      differ += exact.is_valid(as_span(q), we);
      continue;
    }
    const Clearance c = exact.distance(as_span(q), we);
    // Boxes grow along their faces (a superset of the rounded Minkowski sum): >= 10 mm.
    ASSERT_GE(c.distance_mm, c.pair.self() ? 20 - 1e-6 : 10 - 1e-6) << exact.describe(c.pair);
  }
  EXPECT_GT(differ, 0) << "some configurations are valid only without the padding";
}

TEST(CollisionChecker, BoxAsTriangleMeshBlocksLikeTheBox) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  std::mt19937_64 rng(157);
  std::uniform_real_distribution<double> u(0, 1);
  int blocked = 0, total = 0;
  for (int s = 0; s < 10; ++s) {
    // Smaller than any capsule (>= 158 mm long with its caps): no capsule fits inside, so the
    // surface mesh and the solid box must give the same answer.
    const Eigen::Vector3d c(-200 + 400 * u(rng), -200 + 400 * u(rng), 50 + 200 * u(rng));
    BoxObstacle box = box_between(c - Eigen::Vector3d(30, 25, 20), c + Eigen::Vector3d(30, 25, 20));
    box.T_base_box.linear() = Eigen::AngleAxisd(u(rng) * M_PI, random_vec(rng, 1).normalized()).toRotationMatrix();
    const CollisionChecker solid(m, {{"box", box}}), mesh(m, {{"mesh", box_as_mesh(box)}});
    CheckerWorkspace ws(solid), wm(mesh);
    for (int k = 0; k < 1000; ++k) {
      const Eigen::VectorXd q = random_q(m->robot(), rng);
      Invalidity a, b;
      const bool va = solid.is_valid(as_span(q), ws, &a), vb = mesh.is_valid(as_span(q), wm, &b);
      if (va != vb) {
        ASSERT_LT(solid.distance(as_span(q), ws).distance_mm, 1e-3) << "only a grazing contact may differ";
      }
      if (a.kind == Invalidity::Kind::scene_collision) ++blocked;
      ++total;
    }
  }
  EXPECT_GT(blocked, 50);
}

TEST(CollisionChecker, RefusesBadObstaclesAndQWithClearMessages) {
  const auto m = CollisionModel::build(thesis_5dof_model());
  auto message = [&](Obstacle o) {
    try {
      const CollisionChecker c(m, {std::move(o)});
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message({"ball", SphereObstacle{Eigen::Vector3d::Zero(), -1}}), "obstacle 'ball': 'radius_mm' must be a finite number > 0 mm, got -1");
  EXPECT_EQ(message({"", MeshObstacle{{Eigen::Vector3d::Zero()}, {{0, 1, 2}}}}),
            "obstacle #0 (mesh): triangle 0 indexes vertex 1, expected 0..0 (1 vertices)");
  BoxObstacle skew;
  skew.size_mm = Eigen::Vector3d::Ones();
  skew.T_base_box.linear() *= 2;
  EXPECT_NE(message({"b", skew}).find("must be a rotation"), std::string::npos);
  const CollisionChecker checker(m, {});
  CheckerWorkspace ws(checker);
  Invalidity why;
  Eigen::VectorXd q = Eigen::VectorXd::Zero(5);
  q[2] = 4;
  EXPECT_FALSE(checker.is_valid(as_span(q), ws, &why));
  EXPECT_EQ(checker.describe(why, as_span(q)), "joint 2 (elbow) at 4.0000 is outside its limits [-3.1416, 3.1416]");
  const Eigen::VectorXd short_q = Eigen::VectorXd::Zero(3);
  EXPECT_FALSE(checker.is_valid(as_span(short_q), ws, &why));
  EXPECT_EQ(checker.describe(why, as_span(short_q)), "expected 5 finite joint values, got 3");
}

TEST(CollisionModel, So101LoadsItsStlMeshes) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  CollisionModelOptions options;
  options.mesh_dir = builtin_models_dir() + "/so101";
  const auto m = CollisionModel::build(robot, options);
  ASSERT_FALSE(m->capsules());
  int meshes = 0, triangles = 0;
  for (const CollisionLink& l : m->links())
    for (const CollisionBody& b : l.bodies) {
      if (b.kind != BodyKind::mesh) continue;
      ++meshes;
      triangles += b.triangles;
      // Metres in the file, mm here: every part of a desk arm is a few cm to a few dm.
      EXPECT_GT(b.bound_radius_mm, 5) << b.source;
      EXPECT_LT(b.bound_radius_mm, 200) << b.source;
    }
  EXPECT_GE(meshes, 6);
  EXPECT_GT(triangles, 10000);
  const auto again = CollisionModel::build(robot, options);
  EXPECT_EQ(again->key(), m->key());
  EXPECT_EQ(again->acm_seconds(), 0) << "the ACM comes from the cache";
  EXPECT_EQ(again->links()[1].bodies[0].geometry, m->links()[1].bodies[0].geometry) << "the meshes come from the cache";
  const CollisionChecker checker(m, {});
  CheckerWorkspace ws(checker);
  Invalidity why;
  EXPECT_TRUE(checker.is_valid(as_span(robot.home()), ws, &why)) << checker.describe(why, as_span(robot.home()));
  std::cout << "so101: " << m->links().size() << " links, " << meshes << " meshes, " << triangles << " triangles, "
            << m->self_pairs().size() << " checked self pairs, ACM sweep " << m->acm_seconds() << " s\n";
  for (size_t a = 0; a < m->links().size(); ++a)
    for (size_t b = a + 1; b < m->links().size(); ++b)
      std::cout << "  " << m->links()[a].name << " / " << m->links()[b].name << ": " << to_string(m->acm().rule(static_cast<int>(a), static_cast<int>(b))) << "\n";
}

TEST(CollisionModel, MissingMeshIsNamed) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  CollisionModelOptions options;
  options.mesh_dir = "/nonexistent";
  try {
    CollisionModel::build(robot, options);
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/assets/"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("could not be read"), std::string::npos) << e.what();
  }
}

TEST(MeshPaths, ResolveAsTheStationServesThem) {
  EXPECT_EQ(resolve_mesh_path("package://so101/assets/a.stl", "/m"), "/m/assets/a.stl");
  EXPECT_EQ(resolve_mesh_path("assets/a.stl", "/m"), "/m/assets/a.stl");
  EXPECT_EQ(resolve_mesh_path("/abs/a.stl", "/m"), "/abs/a.stl");
  EXPECT_EQ(resolve_mesh_path("file:///abs/a.stl", "/m"), "/abs/a.stl");
  // Nothing after the package name, or another scheme: left as written, so reading it fails
  // naming what the URDF said.
  EXPECT_EQ(resolve_mesh_path("package://so101", "/m"), "package://so101");
  EXPECT_EQ(resolve_mesh_path("http://host/a.stl", "/m"), "http://host/a.stl");
}

// A collision mesh file that is not a mesh: seeded random bytes, an empty file, an ASCII STL with
// no facets, and STLs whose only facet has a corner that is not a number (ASCII "nan", binary
// IEEE NaN: assimp folds it onto another corner) are each refused naming the file, never built.
// A binary STL (80-byte header, facet count, then normal, three corners and a 2-byte attribute
// per facet, little-endian floats) with one facet whose corners are `xyz`.
std::string binary_stl_with_one_facet(const std::array<float, 9>& xyz) {
  std::string out(80, ' ');
  auto put = [&out](const void* p, std::size_t n) { out.append(static_cast<const char*>(p), n); };
  const std::uint32_t count = 1;
  put(&count, 4);
  const std::array<float, 3> normal{0, 0, 1};
  put(normal.data(), 12);
  put(xyz.data(), 36);
  const std::uint16_t attribute = 0;
  put(&attribute, 2);
  return out;
}

TEST(MeshFiles, GarbageIsRefusedNamingTheFile) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("telearm_mesh_garbage_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::mt19937_64 rng(20261217);
  std::string noise(4096, '\0');
  for (char& c : noise) c = static_cast<char>(rng() & 0xff);
  const std::vector<std::pair<std::string, std::string>> files = {
      {"noise.stl", noise},
      {"empty.stl", ""},
      {"no_facets.stl", "solid nothing\nendsolid nothing\n"},
      {"nan_vertex.stl",
       "solid bad\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex nan 1 0\nendloop\nendfacet\nendsolid bad\n"},
      {"nan_binary.stl", binary_stl_with_one_facet({0, 0, 0, 1, 0, 0, std::nanf(""), 1, 0})},
  };
  for (const auto& [name, content] : files) {
    const std::string path = (dir / name).string();
    std::ofstream(path, std::ios::binary) << content;
    try {
      const LoadedMesh m = load_mesh(path);
      ADD_FAILURE() << name << ": expected a refusal, got " << m.vertices.size() << " vertices, " << m.triangles.size() << " triangles";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << name << ": " << e.what();
    }
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace telearm::planning
