// station_input.cpp — the input sources in the control loop (docs/input.md): the selected device
// source's newest sample through the clutch into the servo's input, engaging, disengaging on a
// stale stream, the deadman, an e-stop or a stop. Control thread only; nothing here allocates or
// blocks (the reasons are formatted into the snapshot's fixed buffer).
#include "telearm/station/station.hpp"

#include "telearm/station/station_internal.hpp"
#include "telearm/station/station_planning.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

namespace telearm::station {

namespace {

// How long a device source may be silent before the arm stops following it: a few of its
// sample periods, and never longer than the browser's longest window (motion::kMaxStaleAfterS).
double stale_after_s(InputSource s) noexcept {
  switch (s) {
    case InputSource::leader: return 0.1;  // 200 Hz from our leader firmware and the bus leader
    case InputSource::imu: return 0.25;    // serial IMUs send 20..100 lines a second
    case InputSource::phone: return motion::kMaxStaleAfterS;  // ~60 Hz over a WebSocket, with its jitter
    case InputSource::browser: return motion::kMaxStaleAfterS;
  }
  return 0.1;
}

template <class... Args>
void set_reason(std::array<char, 160>& out, fmt::format_string<Args...> f, Args&&... args) noexcept {
  try {
    const auto r = fmt::format_to_n(out.data(), out.size() - 1, f, std::forward<Args>(args)...);
    *r.out = '\0';
  } catch (...) {
    out[0] = '\0';
  }
}

Eigen::Quaterniond quat(const SourceSample& s) { return {s.wxyz[0], s.wxyz[1], s.wxyz[2], s.wxyz[3]}; }

}  // namespace

void Station::input_disengage(motion::OperatorInput& in, double now, std::string_view why) noexcept {
  if (input_engaged_) {
    // Decelerate and hold where the arm is (the last device target may be ahead of it).
    in = motion::OperatorInput{};
    in.kind = motion::InputKind::joint_jog;
    in.t_s = now;
  }
  input_engaged_ = false;
  follower_.disengage();
  orientation_clutch_.disengage();
  set_reason(work_.input_reason, "{}", why);
}

void Station::input_tick(double now, double dt, motion::OperatorInput& in, bool armed) {
  const InputSource src = active_.source;
  const std::size_t n = static_cast<std::size_t>(dof_);
  work_.input_source = src;
  work_.input_scale = active_.scale[static_cast<std::size_t>(src)];
  work_.input_mapping = active_.mapping;
  work_.input_device_mapping = active_.device_mapping;
  // Every source's newest sample, once a cycle (the selected one's is this cycle's input too).
  std::array<SourceSample, kInputSources> latest;
  for (int i = 0; i < kInputSources; ++i) {
    const std::size_t u = static_cast<std::size_t>(i);
    latest[u] = inputs_.latest(static_cast<InputSource>(i));
    work_.input_available[u] = inputs_.available(static_cast<InputSource>(i));
    work_.input_age_s[u] = latest[u].t_s < 0 ? -1 : std::max(0.0, now - latest[u].t_s);
    work_.input_samples[u] = latest[u].count;
    work_.input_errors[u] = latest[u].errors;
    work_.input_last_error[u] = latest[u].last_error;
  }
  if (input_engaged_ && engaged_source_ != src) input_disengage(in, now, "another source was selected");
  if (src == InputSource::browser) {
    seen_clutch_request_ = active_.clutch_request;
    work_.input_engaged = false;
    work_.input_status = input::FollowStatus::disengaged;
    work_.input_stale = false;
    work_.input_clutch_seen = seen_clutch_request_;
    return;
  }

  const SourceSample& smp = latest[static_cast<std::size_t>(src)];
  // The leader's joints mapped onto the follower's: the first min(leader, follower) of them.
  const std::size_t m = std::min(n, static_cast<std::size_t>(std::clamp(smp.q.count, 0, kMaxDof)));
  const std::span<const double> leader_q(smp.q.q.data(), m);
  const double age = smp.t_s < 0 ? INFINITY : now - smp.t_s;
  const bool fresh = age <= stale_after_s(src);
  const bool tool_mode = active_.mode == Mode::inverse || active_.mode == Mode::restricted || active_.mode == Mode::constrained;
  const bool motion_mode = active_.mode != Mode::trajectory && active_.mode != Mode::planned;
  const std::span<const double> q_cmd = servo_->q_commanded();

  auto try_engage = [&] {
    if (!armed) {
      set_reason(work_.input_reason, "not armed: arm first");
      return;
    }
    if (!fresh) {
      if (smp.t_s < 0) set_reason(work_.input_reason, "no sample from the {} yet", to_string(src));
      else set_reason(work_.input_reason, "the {}'s newest sample is {:.0f} ms old (stale after {:.0f} ms)", to_string(src), age * 1000, stale_after_s(src) * 1000);
      return;
    }
    if (!motion_mode) {
      set_reason(work_.input_reason, "the {} mode drives the arm: choose direct, inverse, restricted or constrained", to_string(active_.mode));
      return;
    }
    if (smp.joints) {
      input::JointFollower::Disagreement d;
      if (!follower_.engage(active_.mapping, leader_q, q_cmd.first(m), &d)) {
        set_reason(work_.input_reason, "leader and follower differ by {:.1f} deg at joint {} '{}' (engage within {:.1f} deg): move the leader closer",
                   d.rad / kDeg, d.joint, d.joint >= 0 ? model_.actuated_joint(d.joint).name : std::string_view("?"),
                   input::JointFollower::Options{}.engage_threshold_rad / kDeg);
        return;
      }
    } else {
      if (!tool_mode) {
        set_reason(work_.input_reason, "the {} turns the tool: choose the inverse, restricted or constrained mode", to_string(src));
        return;
      }
      // The source's reference frame (its heading taken now unless it is fixed), then the references.
      orientation_clutch_.set_frame(input::resolve_frame(input_frames_[static_cast<std::size_t>(src)], smp.sender_frame));
      orientation_clutch_.engage(quat(smp), servo_->T_base_tool_commanded());
      engaged_device_mapping_ = active_.device_mapping;
    }
    input_engaged_ = true;
    engaged_source_ = src;
    jumps_at_engage_ = smp.jumps;
    work_.input_reason[0] = '\0';
  };

  // The operator's clutch (the phone's is its deadman, below).
  if (active_.clutch_request != seen_clutch_request_) {
    seen_clutch_request_ = active_.clutch_request;
    if (!active_.clutch_engage) input_disengage(in, now, "disengaged by the operator");
    else if (!input_engaged_ && src != InputSource::phone) try_engage();
  }
  if (src == InputSource::phone) {
    if (!fresh || !smp.deadman) {
      if (input_engaged_) input_disengage(in, now, !fresh ? "stale: the phone's samples stopped" : "the hold-to-move button was let go");
      if (smp.t_s >= 0 && !smp.deadman) phone_wait_release_ = false;
    } else if (!input_engaged_ && !phone_wait_release_) {
      try_engage();
      if (!input_engaged_) phone_wait_release_ = true;  // refused: press again once it can be taken
    }
  }
  if (input_engaged_ && !fresh) {
    input_disengage(in, now, "stale: no sample within the source's window");
    set_reason(work_.input_reason, "stale: no sample from the {} for {:.0f} ms (window {:.0f} ms): holding; engage again", to_string(src),
               std::isfinite(age) ? age * 1000 : -1.0, stale_after_s(src) * 1000);
    if (src == InputSource::phone) phone_wait_release_ = true;
  }
  if (input_engaged_ && smp.jumps != jumps_at_engage_) {
    // The hub refused a sample as a jump (input_hub.hpp): the device cannot be trusted until the
    // operator looks and engages again.
    input_disengage(in, now, "jump");
    if (smp.jump_joint < 0)
      set_reason(work_.input_reason, "the {} turned {:.0f} deg in {:.0f} ms (faster than a hand turns it): holding; engage again", to_string(src),
                 smp.jump_rad / kDeg, smp.jump_dt_s * 1000);
    else
      set_reason(work_.input_reason, "the {}'s joint {} '{}' jumped {:.0f} deg in {:.0f} ms (faster than a hand moves it: a loose wire or a misread?): holding; engage again",
                 to_string(src), smp.jump_joint,
                 static_cast<std::size_t>(smp.jump_joint) < n ? model_.actuated_joint(smp.jump_joint).name : std::string_view("unmapped"),
                 smp.jump_rad / kDeg, smp.jump_dt_s * 1000);
    if (src == InputSource::phone) phone_wait_release_ = true;
  }
  if (input_engaged_ && !motion_mode) input_disengage(in, now, "the mode changed to one the source cannot drive");
  if (input_engaged_ && !smp.joints && !tool_mode) input_disengage(in, now, "the mode changed to direct: the tool cannot follow the device");

  // Following: the device's sample is this cycle's target.
  if (input_engaged_) {
    const double scale = active_.scale[static_cast<std::size_t>(src)];
    if (smp.joints) {
      in = motion::OperatorInput{};
      in.kind = motion::InputKind::joint_target;
      in.t_s = now;
      for (std::size_t i = 0; i < n; ++i) in.joints[i] = q_cmd[i];  // unmapped joints stay
      follower_.target(leader_q, scale, dt, std::span<double>(in.joints.data(), m));
      if (smp.q.has_gripper && follower_.status() == input::FollowStatus::following) {
        jaw_from_leader_ = true;
        jaw_leader_open_ = std::clamp(smp.q.gripper_open, 0.0, 1.0);
        jaw_inbox_at_release_ = inbox_gripper_;
      }
    } else if (engaged_device_mapping_ == input::OrientationMapping::tilt) {
      // Tilt: the servo's own tool twist (linear only, base frame: the orientation is held),
      // stamped with the sample's time and its source's window, so the servo itself stops it
      // when the samples stop, even before this loop disengages.
      in = motion::OperatorInput{};
      in.kind = motion::InputKind::tool_twist;
      in.t_s = smp.t_s;
      in.stale_after_s = stale_after_s(src);
      in.linear_mm_s = orientation_clutch_.tilt_velocity_mm_s(quat(smp), scale);
      in.angular_rad_s = Eigen::Vector3d::Zero();
    } else {
      in = motion::OperatorInput{};
      in.kind = motion::InputKind::tool_pose;
      in.t_s = now;
      in.T_base_tool = orientation_clutch_.target(quat(smp), scale);
    }
  }
  if (smp.joints && smp.t_s >= 0) {
    const auto d = input::JointFollower::disagreement(leader_q, q_cmd.first(m));
    work_.input_error_rad = d.rad;
    work_.input_error_joint = d.joint;
  }
  work_.input_engaged = input_engaged_;
  work_.input_status = !input_engaged_ ? input::FollowStatus::disengaged : smp.joints ? follower_.status() : input::FollowStatus::following;
  work_.input_stale = !fresh;
  work_.input_clutch_seen = seen_clutch_request_;
}

void Station::settle_jaw() noexcept {
  // The leader's gripper drives the jaw while it follows, and keeps it there after, until the
  // operator's next gripper command (so disengaging never snaps the jaw back).
  if (jaw_from_leader_ && !input_engaged_ && inbox_gripper_ != jaw_inbox_at_release_) jaw_from_leader_ = false;
  if (jaw_from_leader_) active_.gripper_open = jaw_leader_open_;
  // The cycle's jaw is settled: the guard measures it there (an open jaw reaches farther).
  if (guard_ && model_.gripper()) guard_->set_jaw(model_.gripper()->value_at(active_.gripper_open));
}

void Station::require_browser_drives(std::string_view type) const {
  InputSource src;
  {
    std::lock_guard lock(inbox_mu_);
    src = inbox_.source;
  }
  if (src != InputSource::browser)
    throw detail::CommandError(api::ErrorCode::bad_state,
                               fmt::format("{}: the {} drives the arm; select the browser first (input_select)", type, to_string(src)));
}

}  // namespace telearm::station
