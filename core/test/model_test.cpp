// Loading the robot description, and the errors for malformed files and bad joint vectors.
#include "test_helpers.hpp"

#include <algorithm>

using namespace workcell::core;
using namespace workcell::core::testing;

namespace {

const std::string kUrdf = model_file("lrmate200id7l.urdf");
const std::string kDrive = model_file("lrmate200id7l_drivetrain.yaml");
const std::string kCollision = model_file("lrmate200id7l_collision.yaml");

// Expects loading to throw a ModelError whose message contains every fragment.
void expect_load_error(const std::string& urdf, const std::string& drive, const std::string& collision,
                       std::initializer_list<std::string> fragments) {
  try {
    load_robot_model(urdf, drive, collision, "tcp");
    FAIL() << "loading succeeded but should have failed";
  } catch (const ModelError& e) {
    for (const auto& f : fragments) EXPECT_NE(std::string(e.what()).find(f), std::string::npos) << e.what() << " lacks " << f;
  }
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

}  // namespace

TEST(Model, LoadsTheLrMate) {
  const RobotModel& m = robot();
  EXPECT_EQ(m.dof(), 6);
  EXPECT_EQ(m.joints[2].name, "joint_3");
  EXPECT_EQ(m.frames[m.tool_frame].name, "tcp");
  EXPECT_EQ(m.frames[m.frame_id("gripper")].link, 6);  // fixed tool links hang from link_6
  EXPECT_NEAR(m.joints[4].upper, 125.0 * M_PI / 180.0, 1e-5);
  EXPECT_NEAR(m.joints[5].velocity_limit, 1000.0 * M_PI / 180.0, 1e-5);
  EXPECT_EQ(m.collision.size(), 6u);
  EXPECT_DOUBLE_EQ(m.drive.gear_ratio[0], 120.0);
  EXPECT_EQ(m.drive.encoder_counts_per_rev[5], 1048576);
  // The tool (F/T sensor, gripper, handle) is merged into link 6.
  EXPECT_NEAR(m.links[6].mass, 0.12 + 0.0917 + 0.45 + 0.12, 1e-12);
  double total = 0.0;
  for (const auto& l : m.links) total += l.mass;
  EXPECT_NEAR(total, 27.0, 1.0);
}

TEST(Model, FrameLookupNamesTheMissingFrame) {
  EXPECT_THROW(robot().frame_id("nope"), ModelError);
  try {
    robot().frame_id("nope");
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("'nope'"), std::string::npos);
  }
}

TEST(ModelErrors, MissingFile) { expect_load_error("/nonexistent.urdf", kDrive, kCollision, {"/nonexistent.urdf", "cannot open"}); }

TEST(ModelErrors, MalformedXmlNamesTheLine) {
  const std::string bad = write_temp("bad_xml.urdf", "<robot name=\"r\">\n<link name=\"a\">\n</robot>\n");
  expect_load_error(bad, kDrive, kCollision, {"bad_xml.urdf:", "malformed XML"});
}

TEST(ModelErrors, MissingLimitAttribute) {
  const std::string text = replaced(read_file(kUrdf), "velocity=\"5.410521\" ", "");
  expect_load_error(write_temp("no_velocity.urdf", text), kDrive, kCollision, {"no_velocity.urdf:", "joint_2", "'velocity'"});
}

TEST(ModelErrors, NonNumericOrigin) {
  const std::string text = replaced(read_file(kUrdf), "xyz=\"0 0 0.440\"", "xyz=\"0 zero 0.440\"");
  expect_load_error(write_temp("bad_origin.urdf", text), kDrive, kCollision, {"bad_origin.urdf:", "joint_3", "'xyz'"});
}

TEST(ModelErrors, NanMass) {
  const std::string text = replaced(read_file(kUrdf), "<mass value=\"5.10\"/>", "<mass value=\"nan\"/>");
  expect_load_error(write_temp("nan_mass.urdf", text), kDrive, kCollision, {"nan_mass.urdf:", "link_2", "finite"});
}

TEST(ModelErrors, UnknownParentLink) {
  const std::string text = replaced(read_file(kUrdf), "<parent link=\"link_3\"/>", "<parent link=\"link_33\"/>");
  expect_load_error(write_temp("bad_parent.urdf", text), kDrive, kCollision, {"bad_parent.urdf:", "link_33"});
}

TEST(ModelErrors, DriveTrainWrongJointCount) {
  const std::string text = replaced(read_file(kDrive), "[120.0, 120.0, 100.0, 80.0, 80.0, 50.0]", "[120.0, 120.0, 100.0, 80.0, 80.0]");
  expect_load_error(kUrdf, write_temp("short.yaml", text), kCollision, {"short.yaml:", "gear_ratio", "6 numbers", "got 5"});
}

TEST(ModelErrors, DriveTrainNan) {
  const std::string text = replaced(read_file(kDrive), "[6.0e4, 6.0e4, 2.0e4", "[.nan, 6.0e4, 2.0e4");
  expect_load_error(kUrdf, write_temp("nan.yaml", text), kCollision, {"nan.yaml:", "joint_stiffness[0]", "finite"});
}

TEST(ModelErrors, DriveTrainMissingAndUnknownFields) {
  std::string text = read_file(kDrive);
  text = replaced(text, "motor_inertia:", "motor_inertai:");
  expect_load_error(kUrdf, write_temp("typo.yaml", text), kCollision, {"typo.yaml", "motor_inertia"});
}

// A misspelt optional key would otherwise leave the parameter it meant unread: refused with its line.
TEST(ModelErrors, MisspeltDriveTrainKeyIsRefusedWithItsLine) {
  const std::string text = read_file(kDrive) + "gear_ratoi: [1, 1, 1, 1, 1, 1]\n";
  const int line = static_cast<int>(std::count(text.begin(), text.end(), '\n'));
  expect_load_error(kUrdf, write_temp("misspelt.yaml", text), kCollision,
                    {"misspelt.yaml:" + std::to_string(line) + ": field 'gear_ratoi': unknown field"});
}

TEST(ModelErrors, DriveTrainEntryOutOfRangeNamesTheJoint) {
  const std::string text = replaced(read_file(kDrive), "[120.0, 120.0, 100.0, 80.0, 80.0, 50.0]", "[120.0, 120.0, 0.0, 80.0, 80.0, 50.0]");
  expect_load_error(kUrdf, write_temp("zero.yaml", text), kCollision,
                    {"zero.yaml:", ": field 'gear_ratio': entry 2 (joint_3) must be positive, got 0"});
}

TEST(ModelErrors, MisspeltCollisionKeyIsRefused) {
  const std::string text = replaced(read_file(kCollision), "radius: 0.055}", "radius: 0.055, raduis: 0.06}");
  expect_load_error(kUrdf, kDrive, write_temp("c3.yaml", text), {"c3.yaml:", "field 'capsules[3].raduis': unknown field"});
}

TEST(ModelErrors, MalformedYaml) {
  expect_load_error(kUrdf, write_temp("broken.yaml", "gear_ratio: [1, 2\nmotor: {"), kCollision, {"broken.yaml:", "malformed YAML"});
}

TEST(ModelErrors, CollisionUnknownLinkAndBadRadius) {
  const std::string text = read_file(kCollision);
  expect_load_error(kUrdf, kDrive, write_temp("c1.yaml", replaced(text, "link: link_4", "link: link_44")),
                    {"c1.yaml:", "capsules[3]", "link_44"});
  expect_load_error(kUrdf, kDrive, write_temp("c2.yaml", replaced(text, "radius: 0.055}", "radius: -0.055}")),
                    {"c2.yaml:", "capsules[3]", "radius"});
}

TEST(ModelErrors, UnknownToolFrame) {
  try {
    load_robot_model(kUrdf, kDrive, kCollision, "no_such_tool");
    FAIL();
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("no_such_tool"), std::string::npos);
  }
}

TEST(JointVector, WrongSizeAndNanAreNamed) {
  Eigen::VectorXd q5 = Eigen::VectorXd::Zero(5);
  try {
    check_joint_vector(robot(), q5, "q");
    FAIL();
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("expected 6 joint values, got 5"), std::string::npos) << e.what();
  }
  Eigen::VectorXd q = Eigen::VectorXd::Zero(6);
  q[3] = std::nan("");
  try {
    check_joint_vector(robot(), q, "q");
    FAIL();
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("joint_4"), std::string::npos) << e.what();
  }
  q[3] = 0.0;
  EXPECT_NO_THROW(check_joint_vector(robot(), q, "q"));
}
