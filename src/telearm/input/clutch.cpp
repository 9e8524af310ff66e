#include "telearm/input/clutch.hpp"

#include <algorithm>
#include <cmath>

namespace telearm::input {

const char* to_string(FramePreset p) noexcept { return p == FramePreset::ned ? "ned" : "zup"; }
const char* to_string(OrientationMapping m) noexcept { return m == OrientationMapping::tilt ? "tilt" : "orientation"; }

Eigen::Matrix3d preset_rotation(FramePreset p) noexcept {
  return p == FramePreset::ned ? Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix() : Eigen::Matrix3d::Identity();
}

OrientationFrame OrientationFrame::for_preset(FramePreset p) noexcept {
  OrientationFrame f;
  f.preset = p;
  f.forward_device = Eigen::Vector3d::UnitX();
  f.up_device = p == FramePreset::ned ? Eigen::Vector3d(0, 0, -1) : Eigen::Vector3d::UnitZ();
  return f;
}

OrientationFrame resolve_frame(const OrientationFrame& f, SenderFrame sender) noexcept {
  if (!f.preset_from_device || sender == SenderFrame::unknown) return f;
  OrientationFrame r = OrientationFrame::for_preset(sender == SenderFrame::ned ? FramePreset::ned : FramePreset::zup);
  r.heading_at_engage = f.heading_at_engage;
  r.heading_rad = f.heading_rad;
  r.preset_from_device = true;
  return r;
}

OrientationFrame OrientationFrame::phone() noexcept {
  OrientationFrame f = for_preset(FramePreset::zup);
  f.forward_device = Eigen::Vector3d::UnitY();
  return f;
}

double forward_heading_rad(const OrientationFrame& f, const Eigen::Quaterniond& q_ref_device) noexcept {
  const Eigen::Matrix3d R = preset_rotation(f.preset) * q_ref_device.normalized().toRotationMatrix();
  const Eigen::Vector3d fwd = R * f.forward_device.normalized();
  Eigen::Vector3d h(fwd.x(), fwd.y(), 0);
  if (h.norm() < 0.2) {
    // Forward within ~11.5 deg of vertical: the heading is the way the device's up axis leans,
    // backwards when forward points up (a hand pitched nose-up still faces the same way).
    const Eigen::Vector3d up = R * f.up_device.normalized();
    const double s = fwd.z() > 0 ? -1 : 1;
    h = Eigen::Vector3d(s * up.x(), s * up.y(), 0);
  }
  return std::atan2(h.y(), h.x());
}

Eigen::Matrix3d base_from_reference(const OrientationFrame& f, const Eigen::Quaterniond& q_ref_device) noexcept {
  // The heading in the z-up frame: the device's own at engage, or the fixed one converted from
  // the device's yaw sense (ned yaw is clockwise seen from above: its z-up angle is −yaw).
  const double a = f.heading_at_engage ? forward_heading_rad(f, q_ref_device) : (f.preset == FramePreset::ned ? -f.heading_rad : f.heading_rad);
  return Eigen::AngleAxisd(-a, Eigen::Vector3d::UnitZ()).toRotationMatrix() * preset_rotation(f.preset);
}

Eigen::Vector3d tilt_velocity_mm_s(const Eigen::Matrix3d& R_delta_base, double scale, const TiltOptions& o) noexcept {
  // The base's up axis turned by the device's rotation since engaging: its lean is the tilt (a
  // twist about the vertical leaves it where it is), its horizontal part the direction.
  const Eigen::Vector3d up = R_delta_base.col(2);
  const Eigen::Vector2d h(up.x(), up.y());
  const double lean = std::atan2(h.norm(), up.z());
  const double span = std::max(1e-9, o.full_speed_rad - o.dead_zone_rad);
  const double f = std::clamp((lean - o.dead_zone_rad) / span, 0.0, 1.0);
  if (f <= 0 || h.norm() < 1e-12) return Eigen::Vector3d::Zero();
  const Eigen::Vector2d d = h / h.norm();
  const double v = f * std::max(0.0, scale) * o.base_speed_mm_s;
  return {v * d.x(), v * d.y(), 0};
}

void OrientationClutch::engage(const Eigen::Quaterniond& q_ref_device, const Eigen::Isometry3d& T_base_tool) noexcept {
  if (use_frame_) R_base_ref_ = base_from_reference(frame_, q_ref_device);
  q_ref_device0_ = q_ref_device.normalized();
  T_base_tool0_ = T_base_tool;
  engaged_ = true;
}

double OrientationClutch::angle_since_engage_rad(const Eigen::Quaterniond& q_ref_device) const noexcept {
  return Eigen::AngleAxisd(q_ref_device.normalized() * q_ref_device0_.conjugate()).angle();
}

Eigen::Matrix3d OrientationClutch::rotation_since_engage_base(const Eigen::Quaterniond& q_ref_device) const noexcept {
  const Eigen::Matrix3d R_delta_ref = (q_ref_device.normalized() * q_ref_device0_.conjugate()).toRotationMatrix();
  return R_base_ref_ * R_delta_ref * R_base_ref_.transpose();
}

Eigen::Isometry3d OrientationClutch::target(const Eigen::Quaterniond& q_ref_device, double scale) const noexcept {
  // The device's rotation since engaging, in its reference frame (a rotation R_ref_now *
  // R_ref_0^-1: applied on the left, about the reference's axes), then in the base frame.
  Eigen::AngleAxisd d(q_ref_device.normalized() * q_ref_device0_.conjugate());
  if (d.angle() > M_PI) d.angle() -= 2 * M_PI;  // the short way round, so scaling never flips it
  const Eigen::Matrix3d R_delta_ref = Eigen::AngleAxisd(d.angle() * scale, d.axis()).toRotationMatrix();
  Eigen::Isometry3d T = T_base_tool0_;
  T.linear() = R_base_ref_ * R_delta_ref * R_base_ref_.transpose() * T_base_tool0_.linear();
  return T;
}

const char* to_string(FollowStatus s) noexcept {
  switch (s) {
    case FollowStatus::disengaged: return "disengaged";
    case FollowStatus::ramping: return "ramping";
    case FollowStatus::following: return "following";
  }
  return "?";
}

JointFollower::Disagreement JointFollower::disagreement(std::span<const double> leader, std::span<const double> follower) noexcept {
  Disagreement d;
  const std::size_t n = std::min({leader.size(), follower.size(), static_cast<std::size_t>(kMaxDof)});
  for (std::size_t i = 0; i < n; ++i) {
    const double e = std::abs(leader[i] - follower[i]);
    if (e > d.rad || d.joint < 0) d = {e, static_cast<int>(i)};
  }
  return d;
}

bool JointFollower::engage(Mapping mapping, std::span<const double> leader, std::span<const double> follower, Disagreement* why) noexcept {
  n_ = static_cast<int>(std::min({leader.size(), follower.size(), static_cast<std::size_t>(kMaxDof)}));
  mapping_ = mapping;
  if (mapping == Mapping::absolute) {
    const Disagreement d = disagreement(leader.first(static_cast<std::size_t>(n_)), follower.first(static_cast<std::size_t>(n_)));
    if (why) *why = d;
    if (d.rad > o_.engage_threshold_rad) {
      status_ = FollowStatus::disengaged;
      return false;
    }
  }
  for (int i = 0; i < n_; ++i) {
    const std::size_t u = static_cast<std::size_t>(i);
    leader0_[u] = leader[u];
    follower0_[u] = follower[u];
    ramp_[u] = follower[u];
  }
  status_ = mapping == Mapping::absolute ? FollowStatus::ramping : FollowStatus::following;
  return true;
}

int JointFollower::target(std::span<const double> leader, double scale, double dt_s, std::span<double> out) noexcept {
  const int n = std::min({n_, static_cast<int>(leader.size()), static_cast<int>(out.size())});
  if (status_ == FollowStatus::disengaged) return 0;
  if (mapping_ == Mapping::relative) {
    for (int i = 0; i < n; ++i) {
      const std::size_t u = static_cast<std::size_t>(i);
      out[u] = follower0_[u] + scale * (leader[u] - leader0_[u]);
    }
    return n;
  }
  if (status_ == FollowStatus::ramping) {
    // The ramp point moves toward the leader (who may be moving) at the ramp speed, per joint;
    // once it is within ramp_done of the leader on every joint, the follower mirrors.
    const double step = o_.ramp_speed_rad_s * std::max(0.0, dt_s);
    bool done = true;
    for (int i = 0; i < n; ++i) {
      const std::size_t u = static_cast<std::size_t>(i);
      const double e = leader[u] - ramp_[u];
      ramp_[u] += std::clamp(e, -step, step);
      if (std::abs(leader[u] - ramp_[u]) > o_.ramp_done_rad) done = false;
      out[u] = ramp_[u];
    }
    if (done) status_ = FollowStatus::following;
    return n;
  }
  for (int i = 0; i < n; ++i) out[static_cast<std::size_t>(i)] = leader[static_cast<std::size_t>(i)];
  return n;
}

}  // namespace telearm::input
