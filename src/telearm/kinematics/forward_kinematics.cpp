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
// among them: the whole chain unrolled from the model's packed DhChain6, so the frame, the
// angles and their sines stay in registers and the trig of later joints overlaps the frame
// updates of earlier ones.

// sin and cos of three lane pairs. One range check for all six angles: a lane sum within
// range bounds each angle (a NaN fails it); anything else takes the per-lane fallback.
[[gnu::always_inline]] inline void sincos_3x2(const v2d (&v)[3], v2d (&s)[3], v2d (&c)[3]) noexcept {
  using trig_detail::vabs;
  if (all_lanes(vabs(v[0]) + vabs(v[1]) + vabs(v[2]) <= 1e5)) [[likely]] {
    for (int i = 0; i < 3; ++i) fast_sincos2_in_range(v[i], s[i], c[i]);
  } else {
    for (int i = 0; i < 3; ++i) fast_sincos2(v[i], s[i], c[i]);
  }
}

// post_multiply_dh for alpha_kind 1..3 only.
[[gnu::always_inline]] inline void post_multiply_dh_right_angle(Frame& F, double c, double s, const DhChain6& C,
                                                                size_t i) noexcept {
  const Col x = c * F.x + s * F.y;
  const Col u = c * F.y - s * F.x;
  if (C.a_mm[i] != 0) F.p = F.p + C.a_mm[i] * x;
  if (C.d_mm[i] != 0) F.p = F.p + C.d_mm[i] * F.z;
  F.x = x;
  if (C.alpha_kind[i] == 1) {
    F.y = u;
  } else if (C.alpha_kind[i] == 2) {
    F.y = F.z;
    F.z = -u;
  } else {
    F.y = -F.z;
    F.z = u;
  }
}

[[gnu::always_inline]] inline void right_angle_chain(const DhChain6& C, const double* q, Frame& F) noexcept {
  const double* o = C.offset_rad.data();
  const v2d v[3] = {v2d{q[0] + o[0], q[1] + o[1]}, v2d{q[2] + o[2], q[3] + o[3]}, v2d{q[4] + o[4], q[5] + o[5]}};
  v2d s[3], c[3];
  sincos_3x2(v, s, c);
  F.x = {v2d{c[0][0], s[0][0]}, 0};
  const Col u0{v2d{-s[0][0], c[0][0]}, 0};
  F.p = {C.a_mm[0] * F.x.xy, C.d_mm[0]};
  if (C.alpha_kind[0] == 1) {
    F.y = u0;
  } else if (C.alpha_kind[0] == 2) {
    F.y = F.z;
    F.z = -u0;
  } else {
    F.y = -F.z;
    F.z = u0;
  }
  post_multiply_dh_right_angle(F, c[0][1], s[0][1], C, 1);
  post_multiply_dh_right_angle(F, c[1][0], s[1][0], C, 2);
  post_multiply_dh_right_angle(F, c[1][1], s[1][1], C, 3);
  post_multiply_dh_right_angle(F, c[2][0], s[2][0], C, 4);
  post_multiply_dh_right_angle(F, c[2][1], s[2][1], C, 5);
}

[[gnu::always_inline]] inline v2d lo_lanes(v2d a, v2d b) noexcept { return v2d{a[0], b[0]}; }
[[gnu::always_inline]] inline v2d hi_lanes(v2d a, v2d b) noexcept { return v2d{a[1], b[1]}; }

// The spherical-wrist family (DhChain6::Shape::spherical_wrist) in closed form:
//   R06 = Rz(t1) Ry(-t23) W,  W = R36 = Rz(t4) Ry(-t5) Rx(pi) Rz(t6),
//   p = Rz(t1) (a2 c2 + a3 c23, 0, d1 + a2 s2 + a3 s23) + d6 z6,
// with t23 = t2 + t3, so only t1, t2, t23, t4, t5, t6 need sines (docs/kinematics.md). About
// half the arithmetic of the chain product: the rotations' zeros and ones are not multiplied.
// Lanes hold columns 0 and 1 of a row; column 2 is scalar.
[[gnu::always_inline]] inline void spherical_wrist_tool_pose(const DhChain6& C, const double* q, Eigen::Isometry3d& T) noexcept {
  const double* o = C.offset_rad.data();
  const double t2 = q[1] + o[1];
  const v2d v[3] = {v2d{q[0] + o[0], t2}, v2d{t2 + (q[2] + o[2]), q[3] + o[3]}, v2d{q[4] + o[4], q[5] + o[5]}};
  v2d s[3], c[3];
  sincos_3x2(v, s, c);
  const double c1 = c[0][0], s1 = s[0][0], c2 = c[0][1], s2 = s[0][1], c23 = c[1][0], s23 = s[1][0];
  const double c4 = c[1][1], s4 = s[1][1], c5 = c[2][0], s5 = s[2][0], c6 = c[2][1], s6 = s[2][1];
  // W's rows: (W0, W1, W2) = Rz(t4) applied to the rows of Ry(-t5) Rx(pi) Rz(t6) =
  // ((c5 c6, -c5 s6, s5), (-s6, -c6, 0), (s5 c6, -s5 s6, -c5)).
  const v2d v6{c6, -s6}, w6{s6, c6};
  const double c4c5 = c4 * c5, s4c5 = s4 * c5, c4s5 = c4 * s5, s4s5 = s4 * s5;
  const v2d W0 = c4c5 * v6 + s4 * w6, W1 = s4c5 * v6 - c4 * w6, W2 = s5 * v6;
  // M = Ry(-t23) W: rows M0 = c23 W0 - s23 W2, M1 = W1, M2 = s23 W0 + c23 W2 (W22 = -c5).
  const v2d M0 = c23 * W0 - s23 * W2, M2 = s23 * W0 + c23 * W2;
  const double M02 = c23 * c4s5 + s23 * c5, M22 = s23 * c4s5 - c23 * c5;
  // R = Rz(t1) M: rows R0 = c1 M0 - s1 M1, R1 = s1 M0 + c1 M1, R2 = M2.
  const v2d R0 = c1 * M0 - s1 * W1, R1 = s1 * M0 + c1 * W1;
  const v2d cs1{c1, s1}, ncs1{-s1, c1};
  const v2d z_xy = cs1 * M02 + ncs1 * s4s5;  // (R02, R12)
  const double a2 = C.a_mm[1], a3 = C.a_mm[2], d6 = C.d_mm[5];
  const double reach = a2 * c2 + a3 * c23, height = (C.d_mm[0] + a2 * s2) + a3 * s23;
  const v2d p_xy = cs1 * reach + d6 * z_xy;
  const double p_z = height + d6 * M22;
  double* m = T.matrix().data();  // column-major 4x4
  const v2d col0 = lo_lanes(R0, R1), col1 = hi_lanes(R0, R1);
  const v2d col0_zw{M2[0], 0.0}, col1_zw{M2[1], 0.0}, col2_zw{M22, 0.0}, col3_zw{p_z, 1.0};
  std::memcpy(m + 0, &col0, sizeof(v2d));
  std::memcpy(m + 2, &col0_zw, sizeof(v2d));
  std::memcpy(m + 4, &col1, sizeof(v2d));
  std::memcpy(m + 6, &col1_zw, sizeof(v2d));
  std::memcpy(m + 8, &z_xy, sizeof(v2d));
  std::memcpy(m + 10, &col2_zw, sizeof(v2d));
  std::memcpy(m + 12, &p_xy, sizeof(v2d));
  std::memcpy(m + 14, &col3_zw, sizeof(v2d));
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
  const DhChain6& C = model.dh_chain6();
  if (C.shape != DhChain6::Shape::none) {
    Eigen::Isometry3d T;
    if (C.shape == DhChain6::Shape::spherical_wrist) {
      spherical_wrist_tool_pose(C, q.data(), T);
    } else {
      Frame F;
      right_angle_chain(C, q.data(), F);
      F.store(T);
    }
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
