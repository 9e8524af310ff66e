// RobotModel: the const description of a serial arm (joints, fixed transforms, limits, home).
// Built once (from DH rows, a model file, or a URDF chain) and never changed; every algorithm
// takes it by const reference and writes into a caller-owned workspace.
#pragma once

#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace telearm {

/// How a joint moves. `fixed` rows are locked at `fixed_value` (e.g. the thesis's virtual q4):
/// they take part in the chain and its frames but are not part of the joint vector q.
enum class JointType { revolute, prismatic, fixed };

/// Which DH convention the rows of a model were written in (kept for export and display).
enum class DhConvention { standard, modified };

/// DH parameters of one row, in the model's convention. Lengths in mm, angles in rad.
struct DhRow {
  double a_mm = 0;
  double alpha_rad = 0;
  double d_mm = 0;
  double theta_offset_rad = 0;  // for prismatic rows: the fixed theta
};

/// Row-major [R | p] of a rigid transform: the compact form the FK hot path multiplies
/// (12 doubles, no Eigen expression machinery, no calls).
struct Pose3x4 {
  std::array<double, 12> m{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  static Pose3x4 from(const Eigen::Isometry3d& T) noexcept {
    Pose3x4 p;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) p.m[static_cast<size_t>(r * 4 + c)] = T.linear()(r, c);
      p.m[static_cast<size_t>(r * 4 + 3)] = T.translation()[r];
    }
    return p;
  }
  Eigen::Isometry3d to_isometry() const noexcept {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) T.linear()(r, c) = m[static_cast<size_t>(r * 4 + c)];
      T.translation()[r] = m[static_cast<size_t>(r * 4 + 3)];
    }
    return T;
  }
};

/// One joint of the chain. The motion is always about (revolute) or along (prismatic) the local
/// z axis of the frame  T_prev * T_before ; the link frame that follows is
///   T_link = T_prev * T_before * Motion(q + offset) * T_after.
/// Standard DH:  T_before = I,             Motion = Rz(theta) or Tz(d),  T_after = Tz(d)Tx(a)Rx(alpha)
/// Modified DH:  T_before = Rx(alpha)Tx(a), Motion as above,             T_after = Tz(d)
struct Joint {
  std::string name;
  JointType type = JointType::revolute;
  Eigen::Isometry3d T_before = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_after = Eigen::Isometry3d::Identity();
  bool before_is_identity = true;  // lets FK skip one product for standard-DH chains
  Pose3x4 before_3x4, after_3x4;    // T_before, T_after in compact form (set with them)
  // Standard-DH rows also keep the scalars of  Rz(theta) Tz(d) Tx(a) Rx(alpha),  so FK can
  // update the frame's columns directly (about half the flops of a 3x4 product).
  bool standard_dh = false;
  // alpha of 0 and +-90 deg (most arms) turns the y/z update into moves: 0 general, 1 zero,
  // 2 plus 90, 3 minus 90.
  int alpha_kind = 0;
  double cos_alpha = 1, sin_alpha = 0, dh_a_mm = 0, dh_d_mm = 0;
  double cos_theta = 1, sin_theta = 0;  // the fixed theta of a prismatic row
  double offset = 0;               // rad or mm added to q before the motion
  double fixed_value = 0;          // value used when type == fixed (rad or mm)
  double min = 0, max = 0;         // joint limits (rad or mm), min <= max
  double max_velocity = 0;         // rad/s or mm/s, 0 = unspecified
  double home = 0;                 // home value (rad or mm)
  std::optional<DhRow> dh;         // present when the joint came from a DH row
};

/// The constants of a chain of six revolute standard-DH rows whose alphas are 0 or +-90 deg
/// (most arms, the thesis arm among them), packed for the tool-pose hot path: one cache-line
/// pair instead of six Joint records. Filled by from_dh; shape = none for any other chain.
struct DhChain6 {
  enum class Shape : std::uint8_t {
    none,             // not such a chain: FK takes the general path
    right_angle,      // six revolute rows, alpha in {0, +90, -90} deg
    spherical_wrist,  // and alpha = 90, 0, -90, 90, 90, 0 deg, a = 0 a2 a3 0 0 0, d = d1 0 0 0 0 d6:
                      // the thesis family, FK expanded in closed form (docs/kinematics.md)
  };
  Shape shape = Shape::none;
  std::array<std::uint8_t, 6> alpha_kind{};  // as Joint::alpha_kind (1: 0, 2: +90, 3: -90 deg)
  alignas(16) std::array<double, 6> offset_rad{};
  alignas(16) std::array<double, 6> a_mm{};
  alignas(16) std::array<double, 6> d_mm{};
};

/// A primitive or mesh shape attached to a link (URDF <visual>/<collision>), in mm.
enum class ShapeKind { box, cylinder, sphere, mesh };
struct Shape {
  ShapeKind kind = ShapeKind::box;
  Eigen::Vector3d box_size_mm = Eigen::Vector3d::Zero();  // box: full edge lengths x, y, z
  double radius_mm = 0;                                    // cylinder, sphere
  double length_mm = 0;                                    // cylinder, along the shape's z
  std::string mesh_path;                                   // mesh: the filename as written
  Eigen::Vector3d mesh_scale = Eigen::Vector3d::Ones();    // mesh: per-axis scale
  std::string material;                                    // visual material name, may be empty
  Eigen::Isometry3d T_link_shape = Eigen::Isometry3d::Identity();  // shape origin in the link frame
};

/// The shapes of one link and where that link sits: its frame is
///   T_base_link[frame] * T_frame_link   (FkWorkspace indexing; frame = joints().size() is the
/// flange, and links past the tip are folded onto it).
struct LinkGeometry {
  std::string link_name;
  int frame = 0;
  Eigen::Isometry3d T_frame_link = Eigen::Isometry3d::Identity();
  std::vector<Shape> visuals, collisions;
  // The link moves with the gripper's jaw (RobotModel::gripper()): T_frame_link is then the link
  // in the jaw link's frame, which sits at T_base_link[frame] * gripper()->T_frame_jaw(value).
  bool on_jaw = false;
};

/// The gripper's jaw joint: not an arm joint (not in q, not seen by the IK) but kept with its
/// limits so the station can drive it from its `gripper` command (0 closed = min .. 1 open = max)
/// and draw it. URDF import takes a joint that moves a jaw (docs/kinematics.md, "URDF models").
/// Its motion is about (revolute) or along (prismatic) the local z of T_frame_joint, like Joint:
///   jaw link frame = T_base_link[frame] * T_frame_joint * Motion(value) * T_after.
struct GripperJoint {
  std::string name;       // the joint, as the URDF names it
  std::string link_name;  // the jaw link it moves
  JointType type = JointType::revolute;
  int frame = 0;          // the FkWorkspace frame it hangs off (T_base_link index)
  Eigen::Isometry3d T_frame_joint = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_after = Eigen::Isometry3d::Identity();
  double min = 0, max = 0;  // limits (rad or mm), min <= max
  double max_velocity = 0;  // rad/s or mm/s, 0 = unspecified

  /// The joint value (rad or mm) for an opening 0 (closed: min) .. 1 (open: max); clamped.
  double value_at(double open) const noexcept;
  /// The jaw link's frame in frame `frame` at joint value `value` (rad or mm).
  Eigen::Isometry3d T_frame_jaw(double value) const noexcept;
};

class RobotModel {
 public:
  /// Builds from DH rows; validates (finite numbers, min <= max, home within limits).
  /// Throws std::invalid_argument naming the row and field on bad input.
  struct DhJointSpec {
    std::string name;
    JointType type = JointType::revolute;
    DhRow dh;
    double min = -M_PI, max = M_PI;
    double max_velocity = 0;
    double home = 0;
    double fixed_value = 0;
  };
  static RobotModel from_dh(std::string name, DhConvention convention,
                            const std::vector<DhJointSpec>& rows,
                            const Eigen::Isometry3d& T_flange_tool = Eigen::Isometry3d::Identity());

  /// A joint in the uniform form (see Joint): motion about/along local z of T_prev * T_before,
  /// then T_after. Used by URDF import; translations in mm.
  struct JointSpec {
    std::string name;
    JointType type = JointType::revolute;
    Eigen::Isometry3d T_before = Eigen::Isometry3d::Identity();
    Eigen::Isometry3d T_after = Eigen::Isometry3d::Identity();
    double offset = 0;
    double min = -M_PI, max = M_PI;
    double max_velocity = 0;
    double home = 0;
    double fixed_value = 0;
  };
  /// Builds from general joints; the same validation as from_dh plus rigid-transform checks.
  /// `geometry` frames must index 0..specs.size(). Throws std::invalid_argument naming the
  /// joint and field on bad input.
  /// `gripper`, when given, must hang off a frame 0..specs.size() with rigid transforms and
  /// finite limits min <= max.
  static RobotModel from_joints(std::string name, const std::vector<JointSpec>& specs,
                                const Eigen::Isometry3d& T_flange_tool = Eigen::Isometry3d::Identity(),
                                std::vector<LinkGeometry> geometry = {}, std::optional<GripperJoint> gripper = std::nullopt);

  const std::string& name() const { return name_; }
  /// Number of actuated joints (length of q).
  int dof() const { return dof_; }
  /// All rows, fixed ones included, in chain order.
  const std::vector<Joint>& joints() const { return joints_; }
  /// Index into joints() of actuated joint i.
  int joint_index(int actuated) const { return actuated_[static_cast<size_t>(actuated)]; }
  const Joint& actuated_joint(int i) const { return joints_[static_cast<size_t>(joint_index(i))]; }
  std::optional<DhConvention> dh_convention() const { return convention_; }
  /// Extra transform from the last link frame (flange) to the tool point.
  const Eigen::Isometry3d& T_flange_tool() const { return T_flange_tool_; }
  bool tool_is_identity() const { return tool_is_identity_; }
  /// The FK hot path's packed constants (shape none unless the chain qualifies).
  const DhChain6& dh_chain6() const { return dh_chain6_; }

  /// Link shapes (empty for DH models; kept from URDF import).
  const std::vector<LinkGeometry>& link_geometry() const { return geometry_; }
  /// The gripper's jaw joint, when the model has one (URDF import; never part of q).
  const std::optional<GripperJoint>& gripper() const { return gripper_; }
  /// Where the model's relative mesh filenames resolve (load_urdf_model: the URDF file's
  /// directory, absolute); empty for models made in code or from a string.
  const std::string& mesh_dir() const { return mesh_dir_; }
  RobotModel with_mesh_dir(std::string dir) const {
    RobotModel m = *this;
    m.mesh_dir_ = std::move(dir);
    return m;
  }

  /// The same chain with every actuated joint's limits narrowed to [lo, hi] (intersected with
  /// its own; e.g. what the servos reach through the calibration) and home clamped into them.
  /// Throws std::invalid_argument naming the joint when the intersection is empty.
  RobotModel with_narrowed_limits(const Eigen::VectorXd& lo, const Eigen::VectorXd& hi) const;

  Eigen::VectorXd home() const;
  Eigen::VectorXd lower_limits() const;
  Eigen::VectorXd upper_limits() const;
  bool within_limits(const Eigen::VectorXd& q, double tolerance = 1e-12) const;

 private:
  std::string name_;
  std::vector<Joint> joints_;
  std::vector<int> actuated_;
  int dof_ = 0;
  std::optional<DhConvention> convention_;
  Eigen::Isometry3d T_flange_tool_ = Eigen::Isometry3d::Identity();
  bool tool_is_identity_ = true;
  std::vector<LinkGeometry> geometry_;
  std::optional<GripperJoint> gripper_;
  DhChain6 dh_chain6_;
  std::string mesh_dir_;
};

/// Transform helpers in the DH vocabulary (lengths mm, angles rad).
Eigen::Isometry3d rot_x(double angle_rad);
Eigen::Isometry3d rot_z(double angle_rad);
Eigen::Isometry3d trans_x(double mm);
Eigen::Isometry3d trans_z(double mm);

}  // namespace telearm
