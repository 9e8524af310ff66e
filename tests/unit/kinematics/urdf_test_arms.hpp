// The test arms of tests/data (thesis, UR5, Panda-like, SO-101-class) and an independent URDF
// forward kinematics: urdfdom's parsed joints multiplied as  origin * Motion(axis, q)  with
// Eigen's AngleAxis, sharing no code with the importer's z-alignment or with telearm's FK.
#pragma once

#include "telearm/kinematics/ik_numeric.hpp"
#include "telearm/model/model_file.hpp"
#include "telearm/model/urdf_import.hpp"

#include <urdf_parser/urdf_parser.h>

#include <algorithm>
#include <fstream>
#include <ostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace telearm::testing {

inline std::string data_path(const std::string& file) { return std::string(TELEARM_TEST_DATA_DIR) + "/" + file; }

inline std::string read_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// Poses per arm in the big IK property tests (fewer under the sanitizers, which are ~20x slower).
inline int ik_pose_count() {
#ifdef TELEARM_IK_POSES
  return TELEARM_IK_POSES;
#else
  return 10000;
#endif
}

struct TestArm {
  std::string name;       // also the file stem in tests/data
  std::string urdf_file;  // in tests/data
  std::string dh_source;  // built-in name or tests/data json with the DH table it came from; empty if none
  IkMode mode;            // the IK mode the arm is tested in
};

// gtest prints parameters in test names and logs: the arm's name, not its bytes.
inline void PrintTo(const TestArm& arm, std::ostream* os) { *os << arm.name; }

inline std::vector<TestArm> test_arms() {
  return {{"thesis_6dof", "thesis_6dof.urdf", "thesis-6dof", IkMode::full_pose},
          {"ur5", "ur5.urdf", data_path("ur5.json"), IkMode::full_pose},
          {"panda", "panda.urdf", data_path("panda.json"), IkMode::full_pose},
          {"so101_class", "so101_class.urdf", "", IkMode::position_approach}};
}

/// FK of the chain base..tip of a URDF, straight from urdfdom's joints (mm).
class UrdfOracle {
 public:
  explicit UrdfOracle(const std::string& xml, const std::string& base = "", const std::string& tip = "") {
    model_ = urdf::parseURDF(xml);
    if (!model_) throw std::runtime_error("oracle: urdfdom rejected the document");
    urdf::LinkConstSharedPtr b = base.empty() ? model_->getRoot() : model_->getLink(base);
    urdf::LinkConstSharedPtr t = tip.empty() ? nullptr : model_->getLink(tip);
    if (!t) {
      t = b;
      while (!t->child_links.empty()) t = t->child_links.front();
    }
    for (urdf::LinkConstSharedPtr l = t; l != b; l = l->getParent()) joints_.push_back(l->parent_joint);
    std::reverse(joints_.begin(), joints_.end());
  }

  Eigen::Isometry3d fk(const std::vector<double>& q) const {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    size_t k = 0;
    for (const auto& j : joints_) {
      const urdf::Pose& o = j->parent_to_joint_origin_transform;
      double x, y, z, w;
      o.rotation.getQuaternion(x, y, z, w);
      Eigen::Isometry3d X = Eigen::Isometry3d::Identity();
      X.translation() << o.position.x * 1000, o.position.y * 1000, o.position.z * 1000;
      X.linear() = Eigen::Quaterniond(w, x, y, z).toRotationMatrix();
      T = T * X;
      if (j->type == urdf::Joint::FIXED) continue;
      const Eigen::Vector3d axis = Eigen::Vector3d(j->axis.x, j->axis.y, j->axis.z).normalized();
      const double v = q.at(k++);
      if (j->type == urdf::Joint::PRISMATIC)
        T = T * Eigen::Translation3d(axis * v);
      else
        T = T * Eigen::AngleAxisd(v, axis);
    }
    return T;
  }

 private:
  urdf::ModelInterfaceSharedPtr model_;
  std::vector<urdf::JointSharedPtr> joints_;
};

}  // namespace telearm::testing
