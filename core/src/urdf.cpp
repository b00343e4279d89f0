// URDF reader for serial revolute arms. Reads the subset a robot description needs here — links
// with <inertial>, revolute/continuous/fixed joints with <origin>, <axis>, <limit> — and merges
// every fixed child into the moving body it hangs from (as Pinocchio does), keeping its frame.
// Every error names the file, the line and the element or attribute.
#include <tinyxml2.h>

#include <cmath>
#include <map>
#include <sstream>

#include "workcell/core/inertia.hpp"
#include "model_loading.hpp"

namespace workcell::core {
namespace {

class UrdfReader {
 public:
  explicit UrdfReader(std::string path) : path_(std::move(path)) {}

  [[noreturn]] void fail(const tinyxml2::XMLElement* at, const std::string& what) const {
    std::ostringstream s;
    s << path_;
    if (at) s << ":" << at->GetLineNum();
    s << ": " << what;
    throw ModelError(s.str());
  }

  std::string describe(const tinyxml2::XMLElement* e) const {
    const char* name = e->Attribute("name");
    return std::string("<") + e->Name() + ">" + (name ? std::string(" '") + name + "'" : "");
  }

  const char* required_attribute(const tinyxml2::XMLElement* e, const char* attr,
                                 const std::string& context) const {
    const char* v = e->Attribute(attr);
    if (!v) fail(e, context + ": missing attribute '" + attr + "'");
    return v;
  }

  double number(const tinyxml2::XMLElement* e, const char* attr, const std::string& context) const {
    const char* text = required_attribute(e, attr, context);
    char* end = nullptr;
    const double v = std::strtod(text, &end);
    while (end && *end == ' ') ++end;
    if (end == text || (end && *end != '\0') || !std::isfinite(v)) {
      fail(e, context + ": attribute '" + attr + "' must be a finite number, got '" + text + "'");
    }
    return v;
  }

  Eigen::Vector3d vector3(const tinyxml2::XMLElement* e, const char* attr, const std::string& context,
                          const Eigen::Vector3d& fallback) const {
    const char* text = e ? e->Attribute(attr) : nullptr;
    if (!text) return fallback;
    std::istringstream in(text);
    Eigen::Vector3d v;
    for (int i = 0; i < 3; ++i) {
      if (!(in >> v[i]) || !std::isfinite(v[i])) {
        fail(e, context + ": attribute '" + attr + "' must be three finite numbers, got '" + text + "'");
      }
    }
    std::string rest;
    if (in >> rest) fail(e, context + ": attribute '" + attr + "' has more than three numbers: '" + text + "'");
    return v;
  }

  // <origin xyz rpy> as a rigid transform; URDF's rpy is R = Rz(yaw) Ry(pitch) Rx(roll).
  Eigen::Isometry3d origin(const tinyxml2::XMLElement* parent, const std::string& context) const {
    const tinyxml2::XMLElement* o = parent->FirstChildElement("origin");
    const Eigen::Vector3d xyz = vector3(o, "xyz", context + " <origin>", Eigen::Vector3d::Zero());
    const Eigen::Vector3d rpy = vector3(o, "rpy", context + " <origin>", Eigen::Vector3d::Zero());
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = (Eigen::AngleAxisd(rpy.z(), Eigen::Vector3d::UnitZ()) *
                  Eigen::AngleAxisd(rpy.y(), Eigen::Vector3d::UnitY()) *
                  Eigen::AngleAxisd(rpy.x(), Eigen::Vector3d::UnitX()))
                     .toRotationMatrix();
    T.translation() = xyz;
    return T;
  }

  // The <inertial> of a link in the link frame (zero mass when absent).
  Inertia inertial(const tinyxml2::XMLElement* link) const {
    Inertia result;
    const tinyxml2::XMLElement* in = link->FirstChildElement("inertial");
    if (!in) return result;
    const std::string ctx = describe(link) + " <inertial>";
    const tinyxml2::XMLElement* mass = in->FirstChildElement("mass");
    if (!mass) fail(in, ctx + ": missing <mass>");
    result.mass = number(mass, "value", ctx + " <mass>");
    if (result.mass < 0.0) fail(mass, ctx + ": mass must not be negative");
    const tinyxml2::XMLElement* I = in->FirstChildElement("inertia");
    if (!I) fail(in, ctx + ": missing <inertia>");
    const std::string ictx = ctx + " <inertia>";
    Eigen::Matrix3d Ic;
    Ic(0, 0) = number(I, "ixx", ictx);
    Ic(1, 1) = number(I, "iyy", ictx);
    Ic(2, 2) = number(I, "izz", ictx);
    Ic(0, 1) = Ic(1, 0) = number(I, "ixy", ictx);
    Ic(0, 2) = Ic(2, 0) = number(I, "ixz", ictx);
    Ic(1, 2) = Ic(2, 1) = number(I, "iyz", ictx);
    const Eigen::Isometry3d T = origin(in, ctx);
    result.com = T.translation();
    result.rotational = T.linear() * Ic * T.linear().transpose();
    return result;
  }

  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace

void read_urdf(const std::string& path, RobotModel& model, std::vector<UrdfLinkPlacement>& placements) {
  UrdfReader reader(path);
  tinyxml2::XMLDocument doc;
  const tinyxml2::XMLError err = doc.LoadFile(path.c_str());
  if (err == tinyxml2::XML_ERROR_FILE_NOT_FOUND || err == tinyxml2::XML_ERROR_FILE_COULD_NOT_BE_OPENED) {
    throw ModelError(path + ": cannot open the URDF file");
  }
  if (err != tinyxml2::XML_SUCCESS) {
    throw ModelError(path + ":" + std::to_string(doc.ErrorLineNum()) + ": malformed XML: " + doc.ErrorStr());
  }
  const tinyxml2::XMLElement* robot = doc.FirstChildElement("robot");
  if (!robot) reader.fail(doc.RootElement(), "the root element must be <robot>");
  model.name = robot->Attribute("name") ? robot->Attribute("name") : "";

  std::map<std::string, const tinyxml2::XMLElement*> links;
  for (auto* l = robot->FirstChildElement("link"); l; l = l->NextSiblingElement("link")) {
    const char* name = reader.required_attribute(l, "name", "<link>");
    if (!links.emplace(name, l).second) reader.fail(l, std::string("<link> '") + name + "' is defined twice");
  }
  if (links.empty()) reader.fail(robot, "<robot> has no <link>");

  // Joints by parent link, in file order.
  struct JointRef {
    const tinyxml2::XMLElement* element;
    std::string parent, child, type;
  };
  std::multimap<std::string, JointRef> children;
  std::map<std::string, std::string> parent_of;
  for (auto* j = robot->FirstChildElement("joint"); j; j = j->NextSiblingElement("joint")) {
    const std::string ctx = reader.describe(j);
    reader.required_attribute(j, "name", "<joint>");
    JointRef ref{j, "", "", reader.required_attribute(j, "type", ctx)};
    const auto* p = j->FirstChildElement("parent");
    const auto* c = j->FirstChildElement("child");
    if (!p) reader.fail(j, ctx + ": missing <parent>");
    if (!c) reader.fail(j, ctx + ": missing <child>");
    ref.parent = reader.required_attribute(p, "link", ctx + " <parent>");
    ref.child = reader.required_attribute(c, "link", ctx + " <child>");
    if (!links.count(ref.parent)) reader.fail(p, ctx + ": parent link '" + ref.parent + "' is not defined");
    if (!links.count(ref.child)) reader.fail(c, ctx + ": child link '" + ref.child + "' is not defined");
    if (ref.type != "revolute" && ref.type != "continuous" && ref.type != "fixed") {
      reader.fail(j, ctx + ": joint type '" + ref.type + "' is not supported (revolute, continuous, fixed)");
    }
    if (!parent_of.emplace(ref.child, ref.parent).second) {
      reader.fail(c, ctx + ": link '" + ref.child + "' has two parent joints");
    }
    children.emplace(ref.parent, ref);
  }

  std::string root;
  for (const auto& [name, element] : links) {
    if (!parent_of.count(name)) {
      if (!root.empty()) reader.fail(element, "two root links: '" + root + "' and '" + name + "'");
      root = name;
    }
  }
  if (root.empty()) reader.fail(robot, "the links form a cycle: no root link");

  // Walk from the root. Each link hangs from a moving body (link index) at a fixed placement.
  model.links.assign(1, Inertia{});
  model.link_names.assign(1, root);
  model.joints.clear();
  placements.clear();
  struct Pending {
    std::string link;
    int body;
    Eigen::Isometry3d placement;
  };
  std::vector<Pending> stack{{root, 0, Eigen::Isometry3d::Identity()}};
  std::vector<bool> body_has_moving_child(1, false);
  while (!stack.empty()) {
    const Pending at = stack.back();
    stack.pop_back();
    const Inertia own = transformed(reader.inertial(links[at.link]), at.placement);
    accumulate(model.links[at.body], own);
    placements.push_back({at.link, at.body, at.placement, own});
    auto range = children.equal_range(at.link);
    for (auto it = range.first; it != range.second; ++it) {
      const JointRef& ref = it->second;
      const std::string ctx = reader.describe(ref.element);
      const Eigen::Isometry3d origin = at.placement * reader.origin(ref.element, ctx);
      if (ref.type == "fixed") {
        stack.push_back({ref.child, at.body, origin});
        continue;
      }
      if (body_has_moving_child[at.body]) {
        reader.fail(ref.element, ctx + ": the robot must be a serial chain, but link '" +
                                     model.link_names[at.body] + "' already has a moving child joint");
      }
      body_has_moving_child[at.body] = true;
      if (model.dof() >= kMaxDof) reader.fail(ref.element, ctx + ": more than " + std::to_string(kMaxDof) + " joints");
      Joint joint;
      joint.name = ref.element->Attribute("name");
      joint.origin_rotation = origin.linear();
      joint.origin_translation = origin.translation();
      const auto* axis = ref.element->FirstChildElement("axis");
      joint.axis = reader.vector3(axis, "xyz", ctx + " <axis>", Eigen::Vector3d::UnitX());
      if (joint.axis.norm() < 1e-9) reader.fail(axis, ctx + ": <axis> must not be zero");
      joint.axis.normalize();
      const auto* limit = ref.element->FirstChildElement("limit");
      if (ref.type == "revolute") {
        if (!limit) reader.fail(ref.element, ctx + ": a revolute joint needs <limit lower upper velocity effort>");
        joint.lower = reader.number(limit, "lower", ctx + " <limit>");
        joint.upper = reader.number(limit, "upper", ctx + " <limit>");
        if (joint.lower > joint.upper) reader.fail(limit, ctx + ": <limit> lower is above upper");
      } else {
        joint.lower = -1e10;
        joint.upper = 1e10;
        if (!limit) reader.fail(ref.element, ctx + ": a continuous joint needs <limit velocity effort>");
      }
      joint.velocity_limit = reader.number(limit, "velocity", ctx + " <limit>");
      joint.effort_limit = reader.number(limit, "effort", ctx + " <limit>");
      if (joint.velocity_limit <= 0.0) reader.fail(limit, ctx + ": <limit> velocity must be positive");
      if (joint.effort_limit <= 0.0) reader.fail(limit, ctx + ": <limit> effort must be positive");
      model.joints.push_back(joint);
      model.links.emplace_back();
      model.link_names.push_back(ref.child);
      body_has_moving_child.push_back(false);
      stack.push_back({ref.child, model.dof(), Eigen::Isometry3d::Identity()});
    }
  }
  if (model.dof() == 0) reader.fail(robot, "the robot has no revolute or continuous joint");

  model.frames.clear();
  for (const auto& p : placements) model.frames.push_back({p.link, p.body, p.placement, p.inertia});
}

}  // namespace workcell::core
