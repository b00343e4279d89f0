// The C++ readers of the cell's files, each with the fuzz input as the file's whole content
// (written to a temporary file: the readers take paths, as the processes call them). Built once per
// reader (fuzz/CMakeLists.txt), WORKCELL_FUZZ_ENTRY naming it:
//   1  controller_config  rt::load_controller_config   (rt_controller/config/controller.yaml)
//   2  scene              sim::load_scene              (sim_bridge/scenes/*.yaml)
//   3  payload            rt::load_payload             (ft_calibrate's result)
//   4  urdf               core::load_robot_model, the URDF    (model/*.urdf)
//   5  drivetrain         core::load_robot_model, the drive train YAML
//   6  collision          core::load_robot_model, the collision YAML
// (the other two files of the model are the shipped ones). A reader may refuse the file only with
// its documented error (ConfigError, SceneError, ModelError: each names file, line and field);
// any other exception escaping it is a finding, reported and aborted on.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <typeinfo>

#include "workcell/core/config.hpp"
#include "workcell/core/model.hpp"
#if WORKCELL_FUZZ_ENTRY == 1 || WORKCELL_FUZZ_ENTRY == 3
#include "controller.hpp"
#include "payload_identification.hpp"
#elif WORKCELL_FUZZ_ENTRY == 2
#include "scene.hpp"
#endif

namespace {

using namespace workcell;

std::string path;
#if WORKCELL_FUZZ_ENTRY == 1
core::RobotModel* model = nullptr;
#endif

void remove_file() { unlink(path.c_str()); }

void write_input(const uint8_t* data, size_t size) {
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f || std::fwrite(data, 1, size, f) != size || std::fclose(f) != 0) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", path.c_str());
    std::exit(2);
  }
}

void read_file() {
#if WORKCELL_FUZZ_ENTRY == 1
  try {
    rt::load_controller_config(path, *model);
  } catch (const config::ConfigError&) {
  }
#elif WORKCELL_FUZZ_ENTRY == 2
  try {
    sim::load_scene(path);
  } catch (const sim::SceneError&) {
  }
#elif WORKCELL_FUZZ_ENTRY == 3
  try {
    rt::load_payload(path);
  } catch (const config::ConfigError&) {
  }
#elif WORKCELL_FUZZ_ENTRY >= 4 && WORKCELL_FUZZ_ENTRY <= 6
  const std::string dir = core::default_model_dir();
  const std::string urdf = WORKCELL_FUZZ_ENTRY == 4 ? path : dir + "/lrmate200id7l.urdf";
  const std::string drivetrain = WORKCELL_FUZZ_ENTRY == 5 ? path : dir + "/lrmate200id7l_drivetrain.yaml";
  const std::string collision = WORKCELL_FUZZ_ENTRY == 6 ? path : dir + "/lrmate200id7l_collision.yaml";
  try {
    core::load_robot_model(urdf, drivetrain, collision, "tcp");
  } catch (const core::ModelError&) {
  }
#else
#error "WORKCELL_FUZZ_ENTRY: 1 to 6"
#endif
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  char name[] = "/tmp/workcell-fuzz-XXXXXX";
  const int fd = mkstemp(name);
  if (fd < 0) {
    std::perror("fuzz: mkstemp");
    std::exit(2);
  }
  close(fd);
  path = name;
  std::atexit(remove_file);
#if WORKCELL_FUZZ_ENTRY == 1
  try {
    model = new core::RobotModel(core::load_default_robot_model());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: cannot load the robot model: %s\n", e.what());
    std::exit(2);
  }
#endif
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (1u << 20)) return -1;  // no configuration file is near this
  write_input(data, size);
  try {
    read_file();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: the reader let an undocumented %s escape: %s\n", typeid(e).name(), e.what());
    std::abort();
  } catch (...) {
    std::fprintf(stderr, "fuzz: the reader let a non-std exception escape\n");
    std::abort();
  }
  return 0;
}
