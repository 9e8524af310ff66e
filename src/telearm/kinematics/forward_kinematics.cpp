// Forward kinematics over the model's uniform joint form  T_before * Motion(q) * T_after.
// The frame is kept as four column vectors in registers; standard-DH rows update them from
// their scalars directly, other rows multiply by their 3x4 transforms. (Eigen's Transform
// product is an out-of-line call per joint and was slower than all the arithmetic.)
#include "telearm/kinematics/forward_kinematics.hpp"

#include "telearm/kinematics/fast_trig.hpp"

#include <cassert>

namespace telearm {

FkWorkspace::FkWorkspace(const RobotModel& model)
    : T_base_link(model.joints().size() + 1, Eigen::Isometry3d::Identity()),
      T_base_motion(model.joints().size(), Eigen::Isometry3d::Identity()) {}

namespace {

struct Frame {
  Eigen::Vector3d x = Eigen::Vector3d::UnitX(), y = Eigen::Vector3d::UnitY(), z = Eigen::Vector3d::UnitZ(),
                  p = Eigen::Vector3d::Zero();

  Eigen::Isometry3d isometry() const noexcept {
    Eigen::Isometry3d T;
    T.linear().col(0) = x;
    T.linear().col(1) = y;
    T.linear().col(2) = z;
    T.translation() = p;
    T.makeAffine();
    return T;
  }
};

// F <- F * B for a rigid 3x4 B (row-major).
[[gnu::always_inline]] inline void post_multiply(Frame& F, const Pose3x4& B) noexcept {
  const auto& b = B.m;
  const Eigen::Vector3d x = b[0] * F.x + b[4] * F.y + b[8] * F.z;
  const Eigen::Vector3d y = b[1] * F.x + b[5] * F.y + b[9] * F.z;
  const Eigen::Vector3d z = b[2] * F.x + b[6] * F.y + b[10] * F.z;
  F.p += b[3] * F.x + b[7] * F.y + b[11] * F.z;
  F.x = x;
  F.y = y;
  F.z = z;
}

// F <- F * Rz(theta) Tz(d) Tx(a) Rx(alpha), given cos/sin of theta. Branches on the row's
// constant shape (same outcome every call, so predicted) skip the zero terms.
[[gnu::always_inline]] inline void post_multiply_dh(Frame& F, double c, double s, const Joint& j, double d) noexcept {
  const Eigen::Vector3d x = c * F.x + s * F.y;
  const Eigen::Vector3d u = c * F.y - s * F.x;
  if (j.dh_a_mm != 0) F.p += j.dh_a_mm * x;
  if (d != 0) F.p += d * F.z;
  F.x = x;
  switch (j.alpha_kind) {
    case 1:  // alpha = 0
      F.y = u;
      break;
    case 2:  // alpha = +90: y = z, z = -u
      F.y = F.z;
      F.z = -u;
      break;
    case 3:  // alpha = -90: y = -z, z = u
      F.y = -F.z;
      F.z = u;
      break;
    default: {
      const Eigen::Vector3d z = j.cos_alpha * F.z - j.sin_alpha * u;
      F.y = j.cos_alpha * u + j.sin_alpha * F.z;
      F.z = z;
    }
  }
}

constexpr size_t kMaxRows = 16;  // RobotModel::from_dh's limit

// Every joint's sine and cosine first: they depend only on q, so computing them in one pass
// lets the CPU overlap them instead of waiting on the frame chain between them.
struct JointTrig {
  double c[kMaxRows], s[kMaxRows], v[kMaxRows];
};

[[gnu::always_inline]] inline void joint_trig(const RobotModel& model, std::span<const double> q, JointTrig& t) noexcept {
  const auto& joints = model.joints();
  size_t k = 0;
  for (size_t i = 0; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    t.v[i] = (j.type == JointType::fixed ? j.fixed_value : q[k++]) + j.offset;
    if (j.type == JointType::prismatic) {
      t.c[i] = j.cos_theta;
      t.s[i] = j.sin_theta;
    } else {
      fast_sincos(t.v[i], t.s[i], t.c[i]);
    }
  }
}

// F <- F * Motion * T_after (T_before already applied).
[[gnu::always_inline]] inline void apply_joint(Frame& F, const Joint& j, const JointTrig& t, size_t i) noexcept {
  if (j.standard_dh) {
    post_multiply_dh(F, t.c[i], t.s[i], j, j.type == JointType::prismatic ? t.v[i] : j.dh_d_mm);
    return;
  }
  if (j.type == JointType::prismatic) {
    F.p += t.v[i] * F.z;
  } else {
    const Eigen::Vector3d x = t.c[i] * F.x + t.s[i] * F.y;
    F.y = t.c[i] * F.y - t.s[i] * F.x;
    F.x = x;
  }
  post_multiply(F, j.after_3x4);
}

}  // namespace

void forward_kinematics(const RobotModel& model, std::span<const double> q, FkWorkspace& ws) noexcept {
  assert(q.size() == static_cast<size_t>(model.dof()));
  const auto& joints = model.joints();
  JointTrig t;
  joint_trig(model, q, t);
  Frame F;
  ws.T_base_link[0].setIdentity();
  for (size_t i = 0; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    if (!j.before_is_identity && !j.standard_dh) post_multiply(F, j.before_3x4);  // DH rows do it in apply_joint
    ws.T_base_motion[i] = F.isometry();
    apply_joint(F, j, t, i);
    ws.T_base_link[i + 1] = F.isometry();
  }
  ws.T_base_tool = model.tool_is_identity() ? ws.T_base_link.back() : ws.T_base_link.back() * model.T_flange_tool();
}

Eigen::Isometry3d tool_pose(const RobotModel& model, std::span<const double> q) noexcept {
  assert(q.size() == static_cast<size_t>(model.dof()));
  JointTrig t;
  joint_trig(model, q, t);
  Frame F;
  const auto& joints = model.joints();
  for (size_t i = 0; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    if (!j.before_is_identity && !j.standard_dh) post_multiply(F, j.before_3x4);  // DH rows do it in apply_joint
    apply_joint(F, j, t, i);
  }
  const Eigen::Isometry3d T = F.isometry();
  return model.tool_is_identity() ? T : T * model.T_flange_tool();
}

}  // namespace telearm
