// URDF import. urdfdom parses the XML and builds the tree; this file picks the chain, checks
// what urdfdom accepts but a kinematic model must not (zero axes, lower > upper, mimic joints),
// and maps every joint to the uniform form
//   T_child = T_parent * T_origin * Motion_axis(q) = T_parent * (T_origin A) * Motion_z(q) * A^T
// where A is a rotation taking z onto the joint axis. Each joint's fixed part (its origin, the
// fixed joints before it, A) is folded into the previous joint's T_after, so T_before is the
// identity after the first joint and FK does one 3x4 product a joint; fixed joints past the
// last moving one become T_flange_tool. Link frames are then recovered for the geometry as
// T_base_link[i] * T_frame_link. A joint that moves a jaw (see is_jaw_joint) is not an arm joint:
// it becomes the model's GripperJoint, whether it ends the chain or branches off it.
#include "telearm/errors.hpp"
#include "telearm/model/urdf_import.hpp"

#include <console_bridge/console.h>
#include <fmt/format.h>
#include <urdf_parser/urdf_parser.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>
#include <stdexcept>

namespace telearm {
namespace {

constexpr double kMmPerM = 1000.0;

// urdfdom reports why it rejected a document only through console_bridge; collect those lines
// so the exception carries them (and nothing is printed behind the caller's back).
class CapturingOutput : public console_bridge::OutputHandler {
 public:
  void log(const std::string& text, console_bridge::LogLevel level, const char*, int) override {
    if (level >= console_bridge::CONSOLE_BRIDGE_LOG_WARN) {
      if (!text_.empty()) text_ += "; ";
      text_ += text;
    }
  }
  const std::string& text() const { return text_; }

 private:
  std::string text_;
};

std::mutex g_console_mutex;  // console_bridge's handler is process-global

urdf::ModelInterfaceSharedPtr parse(const std::string& xml, const std::string& source) {
  CapturingOutput out;
  urdf::ModelInterfaceSharedPtr model;
  {
    std::lock_guard lock(g_console_mutex);
    console_bridge::useOutputHandler(&out);
    try {
      model = urdf::parseURDF(xml);
    } catch (const std::exception& e) {
      console_bridge::restorePreviousOutputHandler();
      fail(source, fmt::format("urdfdom rejected the document: {}", e.what()));
    }
    console_bridge::restorePreviousOutputHandler();
  }
  if (!model) {
    std::string why = out.text().empty() ? "not a valid URDF document" : out.text();
    if (why.find("root link") != std::string::npos)
      why += " (a link with two parents or a loop of joints: closed kinematic loops are not supported)";
    fail(source, fmt::format("urdfdom rejected the document: {} (expected <robot> with <link>s joined "
                             "into a tree by <joint>s)", why));
  }
  return model;
}

void check_finite(double v, const std::string& source, const std::string& where, const char* field) {
  if (!std::isfinite(v)) fail(source, fmt::format("{}: {} must be a finite number, got {}", where, field, v));
}

Eigen::Isometry3d pose_of(const urdf::Pose& p, const std::string& source, const std::string& where) {
  check_finite(p.position.x, source, where, "<origin xyz> x");
  check_finite(p.position.y, source, where, "<origin xyz> y");
  check_finite(p.position.z, source, where, "<origin xyz> z");
  double x, y, z, w;
  p.rotation.getQuaternion(x, y, z, w);
  for (double v : {x, y, z, w}) check_finite(v, source, where, "<origin rpy>");
  Eigen::Quaterniond q(w, x, y, z);
  if (q.norm() < 1e-9) fail(source, fmt::format("{}: <origin rpy> gives no rotation", where));
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() << p.position.x * kMmPerM, p.position.y * kMmPerM, p.position.z * kMmPerM;
  return T;
}

// A rotation with A * z = axis. Exact for the axes URDFs mostly use (±x, ±y, ±z), so the frames
// stay clean; the shortest-arc rotation otherwise.
Eigen::Matrix3d alignment_of(const Eigen::Vector3d& axis) {
  Eigen::Matrix3d A;
  const Eigen::Vector3d& a = axis;
  if (a.isApprox(Eigen::Vector3d::UnitZ(), 1e-15)) return Eigen::Matrix3d::Identity();
  if (a.isApprox(-Eigen::Vector3d::UnitZ(), 1e-15)) return Eigen::Vector3d(1, -1, -1).asDiagonal();
  if (a.isApprox(Eigen::Vector3d::UnitX(), 1e-15)) {
    A << 0, 0, 1, 0, 1, 0, -1, 0, 0;  // Ry(+90)
    return A;
  }
  if (a.isApprox(-Eigen::Vector3d::UnitX(), 1e-15)) {
    A << 0, 0, -1, 0, 1, 0, 1, 0, 0;  // Ry(-90)
    return A;
  }
  if (a.isApprox(Eigen::Vector3d::UnitY(), 1e-15)) {
    A << 1, 0, 0, 0, 0, 1, 0, -1, 0;  // Rx(-90)
    return A;
  }
  if (a.isApprox(-Eigen::Vector3d::UnitY(), 1e-15)) {
    A << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // Rx(+90)
    return A;
  }
  return Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), a).toRotationMatrix();
}

Shape shape_of(const urdf::GeometrySharedPtr& g, const urdf::Pose& origin, const std::string& material,
               const std::string& source, const std::string& where) {
  if (!g) fail(source, fmt::format("{}: <geometry> is missing or empty (expected box, cylinder, sphere or mesh)", where));
  Shape s;
  s.T_link_shape = pose_of(origin, source, where);
  s.material = material;
  switch (g->type) {
    case urdf::Geometry::BOX: {
      const auto& b = dynamic_cast<const urdf::Box&>(*g);
      s.kind = ShapeKind::box;
      s.box_size_mm << b.dim.x * kMmPerM, b.dim.y * kMmPerM, b.dim.z * kMmPerM;
      for (int i = 0; i < 3; ++i) check_finite(s.box_size_mm[i], source, where, "<box size>");
      break;
    }
    case urdf::Geometry::CYLINDER: {
      const auto& c = dynamic_cast<const urdf::Cylinder&>(*g);
      s.kind = ShapeKind::cylinder;
      s.radius_mm = c.radius * kMmPerM;
      s.length_mm = c.length * kMmPerM;
      check_finite(s.radius_mm, source, where, "<cylinder radius>");
      check_finite(s.length_mm, source, where, "<cylinder length>");
      break;
    }
    case urdf::Geometry::SPHERE: {
      const auto& sp = dynamic_cast<const urdf::Sphere&>(*g);
      s.kind = ShapeKind::sphere;
      s.radius_mm = sp.radius * kMmPerM;
      check_finite(s.radius_mm, source, where, "<sphere radius>");
      break;
    }
    case urdf::Geometry::MESH: {
      const auto& m = dynamic_cast<const urdf::Mesh&>(*g);
      s.kind = ShapeKind::mesh;
      s.mesh_path = m.filename;
      s.mesh_scale << m.scale.x, m.scale.y, m.scale.z;
      for (int i = 0; i < 3; ++i) check_finite(s.mesh_scale[i], source, where, "<mesh scale>");
      break;
    }
  }
  return s;
}

LinkGeometry geometry_of(const urdf::Link& link, int frame, const Eigen::Isometry3d& T_frame_link,
                         const std::string& source) {
  LinkGeometry g;
  g.link_name = link.name;
  g.frame = frame;
  g.T_frame_link = T_frame_link;
  for (size_t i = 0; i < link.visual_array.size(); ++i) {
    const auto& v = link.visual_array[i];
    if (!v) continue;
    g.visuals.push_back(shape_of(v->geometry, v->origin, v->material_name, source,
                                 fmt::format("link '{}', <visual> {}", link.name, i + 1)));
  }
  for (size_t i = 0; i < link.collision_array.size(); ++i) {
    const auto& c = link.collision_array[i];
    if (!c) continue;
    g.collisions.push_back(shape_of(c->geometry, c->origin, "", source,
                                    fmt::format("link '{}', <collision> {}", link.name, i + 1)));
  }
  return g;
}

std::string link_list(const urdf::ModelInterface& model) {
  std::string s;
  for (const auto& [name, link] : model.links_) s += (s.empty() ? "" : ", ") + name;
  return s;
}

urdf::LinkConstSharedPtr find_link(const urdf::ModelInterface& model, const std::string& name, const char* role,
                                   const std::string& source) {
  const urdf::LinkConstSharedPtr link = model.getLink(name);
  if (!link) fail(source, fmt::format("unknown {} link '{}' (links in the document: {})", role, name, link_list(model)));
  return link;
}

void collect_leaves(const urdf::Link& link, std::vector<std::string>& leaves) {
  if (link.child_links.empty()) leaves.push_back(link.name);
  for (const auto& c : link.child_links) collect_leaves(*c, leaves);
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

bool contains_any(const std::string& name, std::initializer_list<const char*> words) {
  const std::string l = lower(name);
  for (const char* w : words)
    if (l.find(w) != std::string::npos) return true;
  return false;
}

bool is_moving(const urdf::Joint& j) {
  return j.type == urdf::Joint::REVOLUTE || j.type == urdf::Joint::CONTINUOUS || j.type == urdf::Joint::PRISMATIC;
}

bool has_moving_joint_below(const urdf::Link& link) {
  for (const auto& j : link.child_joints)
    if (j && is_moving(*j)) return true;
  for (const auto& c : link.child_links)
    if (has_moving_joint_below(*c)) return true;
  return false;
}

// A joint that moves a jaw: a moving joint with nothing moving below it, named like a gripper
// joint (gripper, jaw, finger) or moving a link named like a jaw (jaw, finger). The link rule
// leaves out "gripper": the wrist roll of these arms moves a "gripper_link" (the gripper's body,
// with the jaw below it), and a "Fixed_Jaw" (SO-100) has the moving jaw below it too.
bool is_jaw_joint(const urdf::Joint& j, const urdf::Link& child) {
  if (!is_moving(j) || j.mimic || has_moving_joint_below(child)) return false;
  return contains_any(j.name, {"gripper", "jaw", "finger"}) || contains_any(child.name, {"jaw", "finger"});
}

// A leaf named like a tool frame: *_frame_link, tool*, tcp* (the default tip among several).
bool is_tool_frame_name(const std::string& name) {
  const std::string l = lower(name);
  const std::string suffix = "_frame_link";
  return (l.size() > suffix.size() && l.compare(l.size() - suffix.size(), suffix.size(), suffix) == 0) ||
         l.rfind("tool", 0) == 0 || l.rfind("tcp", 0) == 0;
}

// True when a jaw joint lies between `base` and `leaf` (the leaf moves with a jaw).
bool below_a_jaw(const urdf::Link& leaf, const urdf::Link& base) {
  for (const urdf::Link* l = &leaf; l != &base && l->parent_joint;) {
    const urdf::LinkConstSharedPtr parent = l->getParent();
    if (!parent) break;
    if (is_jaw_joint(*l->parent_joint, *l)) return true;
    l = parent.get();
  }
  return false;
}

std::string joined(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s;
}

// Every link of the subtree at `link`, with its frame in `link`'s frame (the subtree is fixed:
// a jaw has nothing moving below it).
void collect_fixed_subtree(const urdf::Link& link, const Eigen::Isometry3d& T_top_link, const std::string& source,
                           std::vector<std::pair<const urdf::Link*, Eigen::Isometry3d>>& out) {
  out.emplace_back(&link, T_top_link);
  for (const auto& c : link.child_links)
    collect_fixed_subtree(*c, T_top_link * pose_of(c->parent_joint->parent_to_joint_origin_transform, source,
                                                   fmt::format("joint '{}'", c->parent_joint->name)),
                          source, out);
}


// The jaw joint as the model's gripper: its parent link is a chain link (in `geometry` with its
// frame), so the joint frame is T_frame_parent * T_origin * A; the jaw link and the links fixed
// to it join the geometry, on the jaw.
GripperJoint gripper_of(const urdf::Joint& uj, const urdf::ModelInterface& model, std::vector<LinkGeometry>& geometry,
                        const std::string& source) {
  const std::string where = fmt::format("joint '{}' (the gripper)", uj.name);
  const auto parent = std::find_if(geometry.begin(), geometry.end(),
                                   [&](const LinkGeometry& g) { return g.link_name == uj.parent_link_name; });
  if (parent == geometry.end()) fail(source, fmt::format("{}: parent link '{}' is not on the chain", where, uj.parent_link_name));
  GripperJoint g;
  g.name = uj.name;
  g.link_name = uj.child_link_name;
  const bool prismatic = uj.type == urdf::Joint::PRISMATIC;
  g.type = prismatic ? JointType::prismatic : JointType::revolute;
  g.frame = parent->frame;
  Eigen::Vector3d axis(uj.axis.x, uj.axis.y, uj.axis.z);
  for (int i = 0; i < 3; ++i) check_finite(axis[i], source, where, "<axis xyz>");
  if (axis.norm() < 1e-9)
    fail(source, fmt::format("{}: <axis xyz=\"{} {} {}\"> has zero length (expected a direction such as \"0 0 1\")", where,
                             axis.x(), axis.y(), axis.z()));
  const Eigen::Matrix3d A = alignment_of(axis.normalized());
  Eigen::Isometry3d X = parent->T_frame_link * pose_of(uj.parent_to_joint_origin_transform, source, where);
  X.linear() = X.linear() * A;
  g.T_frame_joint = X;
  g.T_after.linear() = A.transpose();
  const double scale = prismatic ? kMmPerM : 1.0;
  if (uj.type == urdf::Joint::CONTINUOUS) {
    g.min = -kContinuousJointLimitRad;
    g.max = kContinuousJointLimitRad;
  } else {
    if (!uj.limits)
      fail(source, fmt::format("{}: a {} joint needs <limit lower=.. upper=..>", where, prismatic ? "prismatic" : "revolute"));
    check_finite(uj.limits->lower, source, where, "<limit lower>");
    check_finite(uj.limits->upper, source, where, "<limit upper>");
    if (uj.limits->lower > uj.limits->upper)
      fail(source, fmt::format("{}: <limit lower=\"{}\" upper=\"{}\">: lower must not exceed upper", where, uj.limits->lower,
                               uj.limits->upper));
    g.min = uj.limits->lower * scale;
    g.max = uj.limits->upper * scale;
  }
  if (uj.limits) {
    check_finite(uj.limits->velocity, source, where, "<limit velocity>");
    g.max_velocity = std::max(0.0, uj.limits->velocity) * scale;
  }
  const urdf::LinkConstSharedPtr jaw_link = model.getLink(uj.child_link_name);
  std::vector<std::pair<const urdf::Link*, Eigen::Isometry3d>> links;
  collect_fixed_subtree(*jaw_link, Eigen::Isometry3d::Identity(), source, links);
  for (const auto& [link, T_jaw_link] : links) {
    LinkGeometry lg = geometry_of(*link, g.frame, T_jaw_link, source);
    lg.on_jaw = true;
    geometry.push_back(std::move(lg));
  }
  return g;
}
}  // namespace

bool is_urdf_path(const std::string& path) {
  return path.size() > 5 && path.compare(path.size() - 5, 5, ".urdf") == 0;
}

RobotModel model_from_urdf_string(const std::string& xml, const UrdfChainSelection& chain, const std::string& source) {
  const urdf::ModelInterfaceSharedPtr model = parse(xml, source);
  const urdf::LinkConstSharedPtr base =
      chain.base_link.empty() ? model->getRoot() : find_link(*model, chain.base_link, "base", source);
  if (!base) fail(source, "the document has no root link");

  urdf::LinkConstSharedPtr tip;
  if (chain.tip_link.empty()) {
    std::vector<std::string> leaves;
    collect_leaves(*base, leaves);
    // Several leaves: the one named like a tool frame, unless it moves with a jaw.
    std::vector<std::string> tools;
    for (const auto& l : leaves)
      if (is_tool_frame_name(l) && !below_a_jaw(*model->getLink(l), *base)) tools.push_back(l);
    if (leaves.size() == 1) {
      tip = model->getLink(leaves.front());
    } else if (tools.size() == 1) {
      tip = model->getLink(tools.front());
    } else {
      fail(source, fmt::format("the tree below link '{}' is not a single chain: it ends in {} leaf links ({}); "
                               "choose one with a tip link (--tip NAME){}", base->name, leaves.size(), joined(leaves),
                               tools.empty() ? std::string(" (none is named like a tool frame: *_frame_link, tool*, tcp*)")
                                             : fmt::format(" ({} are named like a tool frame: {})", tools.size(), joined(tools))));
    }
  } else {
    tip = model->getLink(chain.tip_link);
    if (!tip) {
      std::vector<std::string> leaves;
      collect_leaves(*base, leaves);
      fail(source, fmt::format("unknown tip link '{}' (expected a link below '{}'; its leaf links: {}; links in the document: {})",
                               chain.tip_link, base->name, joined(leaves), link_list(*model)));
    }
  }

  // Walk up from the tip to the base: the joints of the chain, tip first.
  std::vector<urdf::JointConstSharedPtr> path;
  std::vector<urdf::LinkConstSharedPtr> links{tip};
  for (urdf::LinkConstSharedPtr l = tip; l != base;) {
    const urdf::LinkConstSharedPtr parent = l->getParent();
    if (!parent || !l->parent_joint)
      fail(source, fmt::format("tip link '{}' is not below base link '{}' (expected the base to be an ancestor of the tip)",
                               tip->name, base->name));
    path.push_back(l->parent_joint);
    links.push_back(parent);
    l = parent;
  }
  std::reverse(path.begin(), path.end());
  std::reverse(links.begin(), links.end());  // links[k] is the parent of path[k]

  // The gripper: the chain's last moving joint when it moves a jaw (the tool frame is then the
  // jaw's parent link: the chain stops there), else a jaw joint branching off the chain (the
  // deepest one).
  urdf::JointConstSharedPtr jaw;
  for (size_t k = path.size(); k-- > 0;) {
    if (!is_moving(*path[k])) continue;
    if (is_jaw_joint(*path[k], *links[k + 1])) {
      jaw = path[k];
      path.resize(k);
      links.resize(k + 1);
    }
    break;
  }
  if (!jaw) {
    for (size_t k = links.size(); k-- > 0 && !jaw;) {
      for (const auto& j : links[k]->child_joints) {
        if (!j || (k < path.size() && j == path[k])) continue;
        const urdf::LinkConstSharedPtr child = model->getLink(j->child_link_name);
        if (child && is_jaw_joint(*j, *child)) {
          jaw = j;
          break;
        }
      }
    }
  }

  std::vector<RobotModel::JointSpec> specs;
  std::vector<LinkGeometry> geometry;
  // Fixed transforms not yet applied, measured from the last moving joint's child link frame
  // (or from the base link).
  Eigen::Isometry3d pending = Eigen::Isometry3d::Identity();
  // Links hang off frame specs.size(); X_link_frame maps that frame back to the last moving
  // joint's child link (identity until the next joint's fixed part is folded into it).
  struct PendingLink {
    const urdf::Link* link;
    Eigen::Isometry3d T_child_link;  // link frame in the last moving joint's child link frame
  };
  std::vector<PendingLink> hanging{{base.get(), Eigen::Isometry3d::Identity()}};
  auto flush = [&](const Eigen::Isometry3d& T_child_frame) {
    // T_base_link[specs.size()] = T_child * T_child_frame; a link at T_child * L sits at
    // T_base_link[...] * T_child_frame^-1 * L.
    const Eigen::Isometry3d inv = T_child_frame.inverse();
    for (const PendingLink& h : hanging)
      geometry.push_back(geometry_of(*h.link, static_cast<int>(specs.size()), inv * h.T_child_link, source));
    hanging.clear();
  };
  for (size_t k = 0; k < path.size(); ++k) {
    const urdf::Joint& uj = *path[k];
    const std::string where = fmt::format("joint '{}'", uj.name);
    if (uj.mimic)
      fail(source, fmt::format("{}: <mimic joint=\"{}\"> is not supported in the chain (a coupled joint is not an "
                               "independent DOF); remove the mimic or choose a tip link before it", where, uj.mimic->joint_name));
    const Eigen::Isometry3d T_origin = pose_of(uj.parent_to_joint_origin_transform, source, where);
    if (uj.type == urdf::Joint::FIXED) {
      pending = pending * T_origin;
      hanging.push_back({links[k + 1].get(), pending});
      continue;
    }
    if (uj.type != urdf::Joint::REVOLUTE && uj.type != urdf::Joint::CONTINUOUS && uj.type != urdf::Joint::PRISMATIC)
      fail(source, fmt::format("{}: type {} is not supported (expected revolute, continuous, prismatic or fixed)", where,
                               uj.type == urdf::Joint::FLOATING ? "floating" : uj.type == urdf::Joint::PLANAR ? "planar" : "unknown"));
    Eigen::Vector3d axis(uj.axis.x, uj.axis.y, uj.axis.z);
    for (int i = 0; i < 3; ++i) check_finite(axis[i], source, where, "<axis xyz>");
    if (axis.norm() < 1e-9)
      fail(source, fmt::format("{}: <axis xyz=\"{} {} {}\"> has zero length (expected a direction such as \"0 0 1\")",
                               where, axis.x(), axis.y(), axis.z()));
    axis.normalize();

    RobotModel::JointSpec s;
    s.name = uj.name;
    const bool prismatic = uj.type == urdf::Joint::PRISMATIC;
    s.type = prismatic ? JointType::prismatic : JointType::revolute;
    const double scale = prismatic ? kMmPerM : 1.0;
    if (uj.type == urdf::Joint::CONTINUOUS) {
      s.min = -kContinuousJointLimitRad;
      s.max = kContinuousJointLimitRad;
    } else {
      if (!uj.limits)
        fail(source, fmt::format("{}: a {} joint needs <limit lower=.. upper=..>", where, prismatic ? "prismatic" : "revolute"));
      check_finite(uj.limits->lower, source, where, "<limit lower>");
      check_finite(uj.limits->upper, source, where, "<limit upper>");
      if (uj.limits->lower > uj.limits->upper)
        fail(source, fmt::format("{}: <limit lower=\"{}\" upper=\"{}\">: lower must not exceed upper", where,
                                 uj.limits->lower, uj.limits->upper));
      s.min = uj.limits->lower * scale;
      s.max = uj.limits->upper * scale;
    }
    if (uj.limits) {
      check_finite(uj.limits->velocity, source, where, "<limit velocity>");
      if (uj.limits->velocity < 0)
        fail(source, fmt::format("{}: <limit velocity=\"{}\"> must be >= 0", where, uj.limits->velocity));
      s.max_velocity = uj.limits->velocity * scale;
    }
    s.home = std::clamp(0.0, s.min, s.max);
    const Eigen::Matrix3d A = alignment_of(axis);
    // Joint frame (motion about its z) in the previous moving joint's child link frame.
    Eigen::Isometry3d X = pending * T_origin;
    X.linear() = X.linear() * A;
    if (specs.empty()) {
      s.T_before = X;  // from the base link
      flush(Eigen::Isometry3d::Identity());
    } else {
      // Fold into the previous joint's T_after (which already holds its A^T), so this joint's
      // T_before is the identity and FK skips it: one 3x4 product a joint instead of two.
      specs.back().T_after = specs.back().T_after * X;
      flush(X);
    }
    Eigen::Isometry3d T_after = Eigen::Isometry3d::Identity();
    T_after.linear() = A.transpose();
    s.T_after = T_after;
    pending.setIdentity();
    specs.push_back(s);
    hanging.push_back({links[k + 1].get(), Eigen::Isometry3d::Identity()});
  }
  flush(Eigen::Isometry3d::Identity());
  if (specs.empty())
    fail(source, fmt::format("the chain from '{}' to '{}' has no moving joint (expected revolute, continuous or prismatic joints)",
                             base->name, links.back()->name));
  std::optional<GripperJoint> gripper;
  if (jaw) gripper = gripper_of(*jaw, *model, geometry, source);
  const std::string name = model->getName().empty() ? std::string("urdf") : model->getName();
  try {
    return RobotModel::from_joints(name, specs, pending, std::move(geometry), std::move(gripper));
  } catch (const std::invalid_argument& e) {
    fail(source, e.what());
  }
}

RobotModel load_urdf_model(const std::string& path, const UrdfChainSelection& chain) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("cannot open URDF file '{}': expected a readable .urdf file", path));
  std::stringstream ss;
  ss << in.rdbuf();
  return model_from_urdf_string(ss.str(), chain, path).with_mesh_dir(std::filesystem::absolute(path).parent_path().string());
}

}  // namespace telearm
