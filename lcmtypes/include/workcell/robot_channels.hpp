// The names a robot's channels and frames take on the bus: one place for the prefix rule.
// A cell with one robot keeps the plain names (DSA_STATUS, frame base_link); in a cell with several,
// each robot's device and controller channels carry its upper-case name and an underscore before
// them (LEFT_DSA_STATUS) and its frames its lower-case name (left_base_link). Shared channels
// (cameras, OBSTACLES, SIM_CLOCK, SIM_TRUTH, FRAMES, PLAN_*, SKILL_MODEL) take no prefix. The
// Python side is workcell.channels; test_channels.py holds the two to the same names.
#pragma once

#include <cctype>
#include <stdexcept>
#include <string>

namespace workcell {

struct RobotChannels {
  // Throws std::invalid_argument unless `prefix` is "" or [A-Z][A-Z0-9]*_ ("LEFT_").
  explicit RobotChannels(std::string prefix = "") : prefix(check(std::move(prefix))) {}

  std::string prefix;
  std::string dsa_status = prefix + "DSA_STATUS";
  std::string dsa_command = prefix + "DSA_COMMAND";
  std::string ft_wrench = prefix + "FT_WRENCH";
  std::string gripper_command = prefix + "GRIPPER_COMMAND";
  std::string gripper_status = prefix + "GRIPPER_STATUS";
  std::string controller_command = prefix + "CONTROLLER_COMMAND";
  std::string controller_status = prefix + "CONTROLLER_STATUS";
  std::string teleop_target = prefix + "TELEOP_TARGET";
  std::string operator_wrench = prefix + "OPERATOR_WRENCH";

  // The robot's name: "LEFT_" -> "left", "" -> "".
  std::string robot() const {
    std::string name = prefix.empty() ? "" : prefix.substr(0, prefix.size() - 1);
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return name;
  }
  // A frame of this robot: "base_link" -> "left_base_link" (unchanged without a prefix).
  std::string frame(const std::string& name) const { return prefix.empty() ? name : robot() + "_" + name; }

  static std::string check(std::string p) {
    bool ok = p.empty() || (p.size() >= 2 && p.back() == '_' && std::isupper(static_cast<unsigned char>(p[0])));
    for (std::size_t i = 0; ok && i + 1 < p.size(); ++i)
      ok = std::isupper(static_cast<unsigned char>(p[i])) || std::isdigit(static_cast<unsigned char>(p[i]));
    if (!ok) throw std::invalid_argument("a channel prefix is empty or upper-case letters and digits with one '_' at the end, like LEFT_; got '" + p + "'");
    return p;
  }
};

}  // namespace workcell
