#include "telearm/input/clutch.hpp"

#include <algorithm>
#include <cmath>

namespace telearm::input {

void OrientationClutch::engage(const Eigen::Quaterniond& q_ref_device, const Eigen::Isometry3d& T_base_tool) noexcept {
  q_ref_device0_ = q_ref_device.normalized();
  T_base_tool0_ = T_base_tool;
  engaged_ = true;
}

double OrientationClutch::angle_since_engage_rad(const Eigen::Quaterniond& q_ref_device) const noexcept {
  return Eigen::AngleAxisd(q_ref_device.normalized() * q_ref_device0_.conjugate()).angle();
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
