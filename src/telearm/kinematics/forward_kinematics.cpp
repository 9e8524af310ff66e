// Forward kinematics over the model's uniform joint form  T_before * Motion(q) * T_after.
// The frame is kept as four column vectors in registers; standard-DH rows update them from
// their scalars directly, other rows multiply by their 3x4 transforms. (Eigen's Transform
// product is an out-of-line call per joint and was slower than all the arithmetic.)
#include "telearm/kinematics/forward_kinematics.hpp"

#include "telearm/kinematics/fast_trig.hpp"

#include <cassert>
#include <cstring>

namespace telearm {

FkWorkspace::FkWorkspace(const RobotModel& model)
    : T_base_link(model.joints().size() + 1, Eigen::Isometry3d::Identity()),
      T_base_motion(model.joints().size(), Eigen::Isometry3d::Identity()) {}

namespace {

// A 3-vector as an SSE2 pair (x, y) and a scalar z: column updates are two packed and one
// scalar operation instead of three scalar ones (Eigen does not vectorise Vector3d).
struct Col {
  v2d xy;
  double z;
};
[[gnu::always_inline]] inline Col operator*(double a, const Col& u) noexcept { return {a * u.xy, a * u.z}; }
[[gnu::always_inline]] inline Col operator+(const Col& u, const Col& v) noexcept { return {u.xy + v.xy, u.z + v.z}; }
[[gnu::always_inline]] inline Col operator-(const Col& u, const Col& v) noexcept { return {u.xy - v.xy, u.z - v.z}; }
[[gnu::always_inline]] inline Col operator-(const Col& u) noexcept { return {-u.xy, -u.z}; }

struct Frame {
  Col x{{1, 0}, 0}, y{{0, 1}, 0}, z{{0, 0}, 1}, p{{0, 0}, 0};

  void store(Eigen::Isometry3d& T) const noexcept {
    double* m = T.matrix().data();  // column-major 4x4
    store_col(m, x, 0.0);
    store_col(m + 4, y, 0.0);
    store_col(m + 8, z, 0.0);
    store_col(m + 12, p, 1.0);
  }
  [[gnu::always_inline]] static void store_col(double* m, const Col& c, double w) noexcept {
    const v2d zw{c.z, w};
    std::memcpy(m, &c.xy, sizeof(v2d));
    std::memcpy(m + 2, &zw, sizeof(v2d));
  }
  Eigen::Isometry3d isometry() const noexcept {
    Eigen::Isometry3d T;
    store(T);
    return T;
  }
};

// F <- F * B for a rigid 3x4 B (row-major).
[[gnu::always_inline]] inline void post_multiply(Frame& F, const Pose3x4& B) noexcept {
  const auto& b = B.m;
  const Col x = b[0] * F.x + b[4] * F.y + b[8] * F.z;
  const Col y = b[1] * F.x + b[5] * F.y + b[9] * F.z;
  const Col z = b[2] * F.x + b[6] * F.y + b[10] * F.z;
  F.p = F.p + (b[3] * F.x + b[7] * F.y + b[11] * F.z);
  F.x = x;
  F.y = y;
  F.z = z;
}

// F.y, F.z <- the y and z of  [x u F.z] * Rx(alpha)  (F.x already set to x).
[[gnu::always_inline]] inline void apply_alpha(Frame& F, const Col& u, const Joint& j) noexcept {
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
      const Col z = j.cos_alpha * F.z - j.sin_alpha * u;
      F.y = j.cos_alpha * u + j.sin_alpha * F.z;
      F.z = z;
    }
  }
}

// F <- F * Rz(theta) Tz(d) Tx(a) Rx(alpha), given cos/sin of theta. Branches on the row's
// constant shape (same outcome every call, so predicted) skip the zero terms.
[[gnu::always_inline]] inline void post_multiply_dh(Frame& F, double c, double s, const Joint& j, double d) noexcept {
  const Col x = c * F.x + s * F.y;
  const Col u = c * F.y - s * F.x;
  if (j.dh_a_mm != 0) F.p = F.p + j.dh_a_mm * x;
  if (d != 0) F.p = F.p + d * F.z;
  F.x = x;
  apply_alpha(F, u, j);
}

// The same for the first row, from the identity: x = (c, s, 0), u = (-s, c, 0), p = (a x, d).
[[gnu::always_inline]] inline void first_dh(Frame& F, double c, double s, const Joint& j, double d) noexcept {
  F.x = {v2d{c, s}, 0};
  const Col u{v2d{-s, c}, 0};
  F.p = {j.dh_a_mm * F.x.xy, d};
  apply_alpha(F, u, j);
}

constexpr size_t kMaxRows = 16;  // RobotModel::from_dh's limit

// Every joint's sine and cosine first: they depend only on q, so computing them in one pass
// lets the CPU overlap them instead of waiting on the frame chain between them, and two at a
// time (fast_sincos2, no branches).
struct JointTrig {
  alignas(16) double c[kMaxRows], s[kMaxRows], v[kMaxRows];
};

[[gnu::always_inline]] inline void joint_trig(const RobotModel& model, std::span<const double> q, JointTrig& t) noexcept {
  const auto& joints = model.joints();
  const size_t n = joints.size();
  size_t k = 0;
  for (size_t i = 0; i < n; ++i) {
    const Joint& j = joints[i];
    t.v[i] = (j.type == JointType::fixed ? j.fixed_value : q[k++]) + j.offset;
  }
  if (n & 1) t.v[n] = 0;
  for (size_t i = 0; i < n; i += 2) {
    v2d s, c;
    fast_sincos2(v2d{t.v[i], t.v[i + 1]}, s, c);
    t.s[i] = s[0];
    t.s[i + 1] = s[1];
    t.c[i] = c[0];
    t.c[i + 1] = c[1];
  }
  for (size_t i = 0; i < n; ++i) {
    const Joint& j = joints[i];
    if (j.type == JointType::prismatic) {
      t.c[i] = j.cos_theta;
      t.s[i] = j.sin_theta;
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
    F.p = F.p + t.v[i] * F.z;
  } else {
    const Col x = t.c[i] * F.x + t.s[i] * F.y;
    F.y = t.c[i] * F.y - t.s[i] * F.x;
    F.x = x;
  }
  post_multiply(F, j.after_3x4);
}

// The first row starts from the identity: standard-DH rows write the frame directly.
[[gnu::always_inline]] inline size_t first_row(Frame& F, const RobotModel& model, const JointTrig& t) noexcept {
  const Joint& j = model.joints()[0];
  if (!j.standard_dh) return 0;
  first_dh(F, t.c[0], t.s[0], j, j.type == JointType::prismatic ? t.v[0] : j.dh_d_mm);
  return 1;
}

// Six revolute standard-DH rows with alpha of 0 or +-90 deg -- most arms, the thesis arm
// among them: the whole chain unrolled, so the frame, the angles and their sines stay in
// registers and the trig of later joints overlaps the frame updates of earlier ones.
constexpr size_t kUnrolledRows = 6;

bool is_unrolled_dh_chain(const std::vector<Joint>& joints) noexcept {
  if (joints.size() != kUnrolledRows) return false;
  // alpha_kind != 0 only on standard-DH rows
  const auto fits = [](const Joint& j) { return j.type == JointType::revolute && j.alpha_kind != 0; };
  const Joint* J = joints.data();
  return fits(J[0]) && fits(J[1]) && fits(J[2]) && fits(J[3]) && fits(J[4]) && fits(J[5]);
}

// post_multiply_dh for alpha_kind 1..3 only.
[[gnu::always_inline]] inline void post_multiply_dh_right_angle(Frame& F, double c, double s, const Joint& j) noexcept {
  const Col x = c * F.x + s * F.y;
  const Col u = c * F.y - s * F.x;
  if (j.dh_a_mm != 0) F.p = F.p + j.dh_a_mm * x;
  if (j.dh_d_mm != 0) F.p = F.p + j.dh_d_mm * F.z;
  F.x = x;
  if (j.alpha_kind == 1) {
    F.y = u;
  } else if (j.alpha_kind == 2) {
    F.y = F.z;
    F.z = -u;
  } else {
    F.y = -F.z;
    F.z = u;
  }
}

[[gnu::always_inline]] inline void unrolled_dh_chain(const Joint* J, const double* q, Frame& F) noexcept {
  const v2d v01{q[0] + J[0].offset, q[1] + J[1].offset}, v23{q[2] + J[2].offset, q[3] + J[3].offset},
      v45{q[4] + J[4].offset, q[5] + J[5].offset};
  v2d s01, c01, s23, c23, s45, c45;
  // One range check for all six angles: a lane sum within range bounds each angle (a NaN
  // fails it); anything else takes the per-lane fallback.
  using trig_detail::vabs;
  if (all_lanes(vabs(v01) + vabs(v23) + vabs(v45) <= 1e5)) [[likely]] {
    fast_sincos2_in_range(v01, s01, c01);
    fast_sincos2_in_range(v23, s23, c23);
    fast_sincos2_in_range(v45, s45, c45);
  } else {
    fast_sincos2(v01, s01, c01);
    fast_sincos2(v23, s23, c23);
    fast_sincos2(v45, s45, c45);
  }
  F.x = {v2d{c01[0], s01[0]}, 0};
  const Col u0{v2d{-s01[0], c01[0]}, 0};
  F.p = {J[0].dh_a_mm * F.x.xy, J[0].dh_d_mm};
  if (J[0].alpha_kind == 1) {
    F.y = u0;
  } else if (J[0].alpha_kind == 2) {
    F.y = F.z;
    F.z = -u0;
  } else {
    F.y = -F.z;
    F.z = u0;
  }
  post_multiply_dh_right_angle(F, c01[1], s01[1], J[1]);
  post_multiply_dh_right_angle(F, c23[0], s23[0], J[2]);
  post_multiply_dh_right_angle(F, c23[1], s23[1], J[3]);
  post_multiply_dh_right_angle(F, c45[0], s45[0], J[4]);
  post_multiply_dh_right_angle(F, c45[1], s45[1], J[5]);
}

[[gnu::always_inline]] inline void unrolled_tool_pose(const Joint* joints, const double* q, Eigen::Isometry3d& T) noexcept {
  Frame F;
  unrolled_dh_chain(joints, q, F);
  F.store(T);
}

}  // namespace

void forward_kinematics(const RobotModel& model, std::span<const double> q, FkWorkspace& ws) noexcept {
  assert(q.size() == static_cast<size_t>(model.dof()));
  const auto& joints = model.joints();
  JointTrig t;
  joint_trig(model, q, t);
  Frame F;
  ws.T_base_link[0].setIdentity();
  size_t i = 0;
  if (!joints.empty() && joints[0].standard_dh) {
    ws.T_base_motion[0].setIdentity();
    i = first_row(F, model, t);
    F.store(ws.T_base_link[1]);
  }
  for (; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    if (!j.before_is_identity && !j.standard_dh) post_multiply(F, j.before_3x4);  // DH rows do it in apply_joint
    F.store(ws.T_base_motion[i]);
    apply_joint(F, j, t, i);
    F.store(ws.T_base_link[i + 1]);
  }
  ws.T_base_tool = model.tool_is_identity() ? ws.T_base_link.back() : ws.T_base_link.back() * model.T_flange_tool();
}

Eigen::Isometry3d tool_pose(const RobotModel& model, std::span<const double> q) noexcept {
  assert(q.size() == static_cast<size_t>(model.dof()));
  if (is_unrolled_dh_chain(model.joints())) {
    Eigen::Isometry3d T;
    unrolled_tool_pose(model.joints().data(), q.data(), T);
    if (!model.tool_is_identity()) T = T * model.T_flange_tool();
    return T;
  }
  JointTrig t;
  joint_trig(model, q, t);
  Frame F;
  const auto& joints = model.joints();
  size_t i = joints.empty() ? 0 : first_row(F, model, t);
  for (; i < joints.size(); ++i) {
    const Joint& j = joints[i];
    if (!j.before_is_identity && !j.standard_dh) post_multiply(F, j.before_3x4);  // DH rows do it in apply_joint
    apply_joint(F, j, t, i);
  }
  Eigen::Isometry3d T;
  F.store(T);
  if (!model.tool_is_identity()) T = T * model.T_flange_tool();
  return T;
}

}  // namespace telearm
