// The live clearance query (CollisionChecker::live_distance, asked by the station's guard every
// control cycle) allocates nothing: counted on the calling thread over 64 seeded random
// configurations, on the thesis 5-DOF arm (capsules) among a sphere, a box, a cylinder and a mesh
// and on the SO-101 (meshes) among a sphere, a box, a cylinder and a table. The same answers are
// checked against the exact FCL distance (distance()) so the count is of a query that works.
#include "allocation_counter.hpp"

#include "telearm/model/builtin_models.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/planning/collision_checker.hpp"

#include <gtest/gtest.h>

#include <random>

namespace telearm::planning {
namespace {

std::vector<Eigen::VectorXd> random_configurations(const RobotModel& robot, std::uint64_t seed, int n) {
  std::mt19937_64 rng(seed);
  std::vector<Eigen::VectorXd> out;
  for (int i = 0; i < n; ++i) {
    Eigen::VectorXd q(robot.dof());
    for (int j = 0; j < robot.dof(); ++j)
      q[j] = std::uniform_real_distribution<double>(robot.actuated_joint(j).min, robot.actuated_joint(j).max)(rng);
    out.push_back(q);
  }
  return out;
}

struct Count {
  long allocations = 0;
  int contacts = 0, apart = 0;
};

// Every query's answer next to the exact one: never above it, at most live_error_mm() below.
Count count_live(const CollisionChecker& checker, const std::vector<Eigen::VectorXd>& qs, std::vector<Clearance>& live) {
  CheckerWorkspace ws(checker);
  live.assign(qs.size(), Clearance{});  // allocated before counting
  Count c;
  const long before = testing::thread_allocation_count();
  for (size_t i = 0; i < qs.size(); ++i) live[i] = checker.live_distance(std::span<const double>(qs[i].data(), qs[i].size()), ws);
  c.allocations = testing::thread_allocation_count() - before;
  for (const Clearance& l : live) (l.contact ? c.contacts : c.apart)++;
  return c;
}

void expect_within_bound(const CollisionChecker& checker, const std::vector<Eigen::VectorXd>& qs, const std::vector<Clearance>& live, bool self_exact) {
  CheckerWorkspace ws(checker);
  for (size_t i = 0; i < qs.size(); ++i) {
    const Clearance exact = checker.distance(std::span<const double>(qs[i].data(), qs[i].size()), ws);
    if (!exact.pair.valid()) continue;
    // The live query leaves out the links no joint moves; and on mesh arms the exact distance
    // leaves self pairs of two meshes out of its measure (is_valid's contact only).
    if (checker.model().links()[static_cast<size_t>(exact.pair.link_a)].depth == 0) continue;
    if (!self_exact && exact.pair.self() && !exact.contact) continue;
    EXPECT_LE(live[i].distance_mm, exact.distance_mm + 1e-4) << "q #" << i << ": live " << checker.describe(live[i].pair) << " "
                                                            << live[i].distance_mm << ", exact " << checker.describe(exact.pair) << " "
                                                            << exact.distance_mm;
    EXPECT_GE(live[i].distance_mm, exact.distance_mm - checker.live_error_mm() - 1e-4) << "q #" << i;
    if (!live[i].contact) {
      EXPECT_NEAR((live[i].point_a_mm - live[i].point_b_mm).norm(), live[i].distance_mm, 1e-6) << "q #" << i;
    }
  }
}

TEST(LiveDistanceNoAllocation, ThesisArmAmongASphereABoxACylinderAndAMesh) {
  const RobotModel robot = thesis_5dof_model();
  const auto model = CollisionModel::build(robot);
  Eigen::Isometry3d T_cyl = Eigen::Isometry3d::Identity();
  T_cyl.translation() = Eigen::Vector3d(-150, 250, 200);
  T_cyl.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const std::vector<Obstacle> scene = {
      {"ball", SphereObstacle{Eigen::Vector3d(250, 100, 250), 60}},
      {"crate", box_between(Eigen::Vector3d(150, -300, 0), Eigen::Vector3d(320, -150, 180))},
      {"post", CylinderObstacle{T_cyl, 40, 300}},
      {"bin", box_as_mesh(box_between(Eigen::Vector3d(-350, -250, 50), Eigen::Vector3d(-200, -100, 250)))},
  };
  const CollisionChecker checker(model, scene);
  const auto qs = random_configurations(robot, 0xa110c, 64);
  std::vector<Clearance> live;
  const Count c = count_live(checker, qs, live);
  EXPECT_EQ(c.allocations, 0) << "live_distance allocated on the thesis arm";
  EXPECT_GT(c.apart, 5);
  std::cout << "thesis arm: " << c.allocations << " allocations over 64 queries (" << c.contacts << " in contact, " << c.apart << " apart)\n";
  expect_within_bound(checker, qs, live, true);
  // Only the mesh obstacle's spheres are approximate: the bound is its sphere diameter.
  EXPECT_NEAR(checker.live_error_mm(), kLiveSphereCell_mm * std::sqrt(3.0), 1e-9);
}

TEST(LiveDistanceNoAllocation, So101AmongASphereABoxACylinderAndATable) {
  const RobotModel robot = load_urdf_model(builtin_model_urdf_path("so101"));
  const auto model = CollisionModel::build(robot);
  Eigen::Isometry3d T_cyl = Eigen::Isometry3d::Identity();
  T_cyl.translation() = Eigen::Vector3d(0, -220, 150);
  const std::vector<Obstacle> scene = {
      {"ball", SphereObstacle{Eigen::Vector3d(220, 80, 150), 35}},
      {"crate", box_between(Eigen::Vector3d(150, -120, 0), Eigen::Vector3d(230, -40, 90))},
      {"post", CylinderObstacle{T_cyl, 25, 300}},
      {"table", box_between(Eigen::Vector3d(-400, -400, -30), Eigen::Vector3d(400, 400, -8))},
  };
  const CollisionChecker checker(model, scene);
  const auto qs = random_configurations(robot, 0x50101, 64);
  std::vector<Clearance> live;
  const Count c = count_live(checker, qs, live);
  EXPECT_EQ(c.allocations, 0) << "live_distance allocated on the SO-101";
  EXPECT_GT(c.apart, 5);
  EXPECT_GT(c.contacts, 0) << "some random configurations touch the table or the obstacles";
  std::cout << "SO-101: " << c.allocations << " allocations over 64 queries (" << c.contacts << " in contact, " << c.apart << " apart)\n";
  expect_within_bound(checker, qs, live, false);
}

TEST(LiveDistanceNoAllocation, Ur5CylindersAmongABoxAndACylinder) {
  // Cylinder links against a box and a cylinder: the solid-solid pairs (GJK of our own).
  const RobotModel robot = load_urdf_model(std::string(TELEARM_TEST_DATA_DIR) + "/ur5.urdf");
  Eigen::Isometry3d T_cyl = Eigen::Isometry3d::Identity();
  T_cyl.translation() = Eigen::Vector3d(-300, 300, 300);
  const CollisionChecker checker(CollisionModel::build(robot), {{"crate", box_between(Eigen::Vector3d(250, -350, 0), Eigen::Vector3d(500, -100, 300))},
                                                                {"post", CylinderObstacle{T_cyl, 60, 600}}});
  const auto qs = random_configurations(robot, 0x0e5, 64);
  std::vector<Clearance> live;
  const Count c = count_live(checker, qs, live);
  EXPECT_EQ(c.allocations, 0) << "live_distance allocated on the UR5";
  EXPECT_GT(c.apart, 5);
  std::cout << "UR5: " << c.allocations << " allocations over 64 queries (" << c.contacts << " in contact, " << c.apart << " apart)\n";
  expect_within_bound(checker, qs, live, true);
  EXPECT_EQ(checker.live_error_mm(), 0) << "no mesh: every pair exact";
}

TEST(LiveDistanceNoAllocation, TheFclPathItReplacesDoesAllocate) {
  // The peer the bench compares with: the counter sees FCL's allocations (so a 0 above means
  // something).
  const RobotModel robot = thesis_5dof_model();
  CheckerOptions o;
  o.own_live_code = false;
  const CollisionChecker checker(CollisionModel::build(robot),
                                 {{"crate", box_between(Eigen::Vector3d(150, -300, 0), Eigen::Vector3d(320, -150, 180))},
                                  {"bin", box_as_mesh(box_between(Eigen::Vector3d(-350, -250, 50), Eigen::Vector3d(-200, -100, 250)))}},
                                 o);
  std::vector<Clearance> live;
  EXPECT_GT(count_live(checker, random_configurations(robot, 0xa110c, 64), live).allocations, 0);
}

}  // namespace
}  // namespace telearm::planning
