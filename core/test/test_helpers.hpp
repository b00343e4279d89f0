// Shared by the core tests: the default robot, random configurations, temp files.
#pragma once

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <random>
#include <string>

#include "workcell/core/model.hpp"

namespace workcell::core::testing {

inline const RobotModel& robot() {
  static const RobotModel model = load_default_robot_model();
  return model;
}

// Uniform within the joint limits (joint 6 folded to one turn to keep tests readable).
inline Eigen::VectorXd random_configuration(const RobotModel& model, std::mt19937& rng, double margin = 0.0) {
  Eigen::VectorXd q(model.dof());
  for (int i = 0; i < model.dof(); ++i) {
    const double lo = std::max(model.joints[i].lower, -3.1) + margin, hi = std::min(model.joints[i].upper, 3.1) - margin;
    q[i] = std::uniform_real_distribution<double>(lo, hi)(rng);
  }
  return q;
}

inline std::string write_temp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + name;
  std::ofstream(path) << text;
  return path;
}

inline std::string read_file(const std::string& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

inline std::string model_file(const std::string& name) { return std::string(WORKCELL_MODEL_DIR) + "/" + name; }

}  // namespace workcell::core::testing
