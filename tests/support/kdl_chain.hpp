// Builds the Orocos KDL chain of a telearm DH model: KDL is our independent oracle in the
// tests and the peer in the benchmarks, never a dependency of the station itself.
#pragma once

#include "telearm/model/robot_model.hpp"

#include <kdl/chain.hpp>
#include <kdl/frames.hpp>

#include <stdexcept>

namespace telearm::testing {

/// length_scale converts the model's mm (e.g. 1e-3 for a chain in metres, as KDL's solvers'
/// default tolerances assume).
inline KDL::Chain kdl_chain_of(const RobotModel& model, double length_scale = 1.0) {
  if (!model.dh_convention()) throw std::invalid_argument("kdl_chain_of: only DH models are mapped");
  const bool modified = *model.dh_convention() == DhConvention::modified;
  KDL::Chain chain;
  for (const Joint& j : model.joints()) {
    const DhRow& r = j.dh.value();
    if (j.type == JointType::prismatic) throw std::invalid_argument("kdl_chain_of: prismatic rows are not mapped");
    // Segment tip = joint pose * f_tip = Rz(q) * Rz(theta) Tz(d) Tx(a) Rx(alpha).
    const double theta = r.theta_offset_rad + (j.type == JointType::fixed ? j.fixed_value : 0.0);
    const KDL::Joint joint = j.type == JointType::fixed ? KDL::Joint(KDL::Joint::None) : KDL::Joint(KDL::Joint::RotZ);
    if (modified) {
      // Modified (Craig) DH row Rx(alpha) Tx(a) Rz(theta + q) Tz(d): the joint sits in the
      // middle, so split it into a fixed segment (Rx Tx Rz(theta)) and a moving one (Rz(q) Tz(d)).
      chain.addSegment(KDL::Segment(j.name + "_fixed", KDL::Joint(KDL::Joint::None),
                                    KDL::Frame(KDL::Rotation::RotX(r.alpha_rad), KDL::Vector(0, 0, 0)) *
                                        KDL::Frame(KDL::Vector(r.a_mm * length_scale, 0, 0)) *
                                        KDL::Frame(KDL::Rotation::RotZ(theta))));
      chain.addSegment(KDL::Segment(j.name, joint, KDL::Frame(KDL::Vector(0, 0, r.d_mm * length_scale))));
    } else {
      chain.addSegment(KDL::Segment(j.name, joint, KDL::Frame::DH(r.a_mm * length_scale, r.alpha_rad, r.d_mm * length_scale, theta)));
    }
  }
  return chain;
}

}  // namespace telearm::testing
