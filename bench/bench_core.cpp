// bench_core: per-call time of the robot model core (workcell_core) side by side with Pinocchio on
// the same robot, in the same run. See bench/README.md for what each row measures. Pinocchio's
// model is built from workcell's (describe() below; no URDF parser, see pinocchio_reference.hpp);
// the agreement check before the timings shows that the two are the same.
//
// Method: a fixed set of random configurations (fixed seed); each operation is timed in batches of
// calls cycling through that set, the batch size calibrated to about 100 us; workcell and
// Pinocchio batches alternate so that both see the same machine noise; the figure is the median
// over batches of the mean time per call. Every result feeds a volatile sink so that no call can be
// dropped.
//
// Usage: bench_core [--batches N] [--json PATH]
//   --json PATH  where to write the medians for bench_core_python.py (default: next to this
//                executable, bench_core_results.json)
#include <Eigen/Core>
#include <Eigen/Geometry>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <functional>
#include <tuple>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

#include "workcell/core/arguments.hpp"
#include "workcell/core/dynamics.hpp"
#include "workcell/core/inverse_kinematics.hpp"
#include "workcell/core/kinematics.hpp"
#include "workcell/core/model.hpp"

#ifdef WORKCELL_BENCH_HAVE_PINOCCHIO
#include "pinocchio_reference.hpp"
#endif

namespace wc = workcell::core;

namespace {

volatile double g_sink = 0.0;

// ---------------------------------------------------------------- configurations (fixed seed)

// SplitMix64: fully specified, so the configurations are the same with every standard library
// (std::uniform_real_distribution is not).
struct Rng {
  std::uint64_t s;
  std::uint64_t next() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform(double lo, double hi) { return lo + (hi - lo) * static_cast<double>(next() >> 11) * 0x1.0p-53; }
};

constexpr int kConfigs = 256;
constexpr std::uint64_t kSeed = 20240611;
constexpr double kSeedPerturbation = 0.1;  // rad: IK seed = true configuration + U(-0.1, 0.1) per joint

struct Inputs {
  std::vector<Eigen::VectorXd> q, qd, qdd, seed;
  std::vector<Eigen::Isometry3d> target;  // tool pose at q
};

Inputs make_inputs(const wc::RobotModel& model) {
  const int n = model.dof();
  const wc::VectorJ lo = model.lower_limits(), hi = model.upper_limits();
  Rng rng{kSeed};
  Inputs in;
  wc::RobotData data(model);
  for (int k = 0; k < kConfigs; ++k) {
    Eigen::VectorXd q(n), qd(n), qdd(n), seed(n);
    for (int i = 0; i < n; ++i) {
      // Inside the limits with a margin, so that a perturbed seed stays within them too.
      const double margin = 0.05 * (hi[i] - lo[i]);
      q[i] = rng.uniform(lo[i] + margin, hi[i] - margin);
      qd[i] = rng.uniform(-1.0, 1.0);
      qdd[i] = rng.uniform(-2.0, 2.0);
      seed[i] = q[i] + rng.uniform(-kSeedPerturbation, kSeedPerturbation);
    }
    wc::forward_kinematics(model, data, q);
    in.q.push_back(q);
    in.qd.push_back(qd);
    in.qdd.push_back(qdd);
    in.seed.push_back(seed);
    in.target.push_back(wc::frame_pose(model, data, model.tool_frame));
  }
  return in;
}

// ---------------------------------------------------------------- timing harness

using Clock = std::chrono::steady_clock;
using CallFn = std::function<double(int)>;  // one call on configuration k; returns a value to sink

// Mean ns per call over `iterations` calls, cycling through the configurations from *k on.
double time_batch(const CallFn& f, long iterations, int* k) {
  double acc = 0.0;
  int j = *k;
  const auto t0 = Clock::now();
  for (long i = 0; i < iterations; ++i) {
    acc += f(j);
    if (++j == kConfigs) j = 0;
  }
  const auto t1 = Clock::now();
  *k = j;
  g_sink = g_sink + acc;
  return std::chrono::duration<double, std::nano>(t1 - t0).count() / static_cast<double>(iterations);
}

// Calls per batch so that a batch lasts about target_ns (at least one call).
long calibrate(const CallFn& f, double target_ns) {
  int k = 0;
  time_batch(f, 64, &k);  // warm caches and branch predictors
  std::vector<double> t;
  for (int r = 0; r < 9; ++r) t.push_back(time_batch(f, 64, &k));
  std::nth_element(t.begin(), t.begin() + 4, t.end());
  return std::max(1L, static_cast<long>(target_ns / t[4]));
}

struct Stats {
  double median = NAN, q25 = NAN, q75 = NAN;
};

Stats summarize(std::vector<double> v) {
  Stats s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  auto at = [&](double p) {
    const double x = p * static_cast<double>(v.size() - 1);
    const std::size_t i = static_cast<std::size_t>(x);
    const double frac = x - static_cast<double>(i);
    return i + 1 < v.size() ? v[i] * (1.0 - frac) + v[i + 1] * frac : v[i];
  };
  s.median = at(0.5);
  s.q25 = at(0.25);
  s.q75 = at(0.75);
  return s;
}

// Short batches (~100 us, well under a scheduler time slice, so that a preemption by another
// process spoils few of them), alternating a and b so both see the same machine state; the median
// over batches of the mean per call. b may be empty (no reference).
constexpr double kBatchNs = 1.0e5;
std::pair<Stats, Stats> compare(const CallFn& a, const CallFn& b, int batches) {
  const long na = calibrate(a, kBatchNs);
  const long nb = b ? calibrate(b, kBatchNs) : 0;
  int ka = 0, kb = 0;
  for (int w = 0; w < 10; ++w) {  // warm-up
    time_batch(a, na, &ka);
    if (b) time_batch(b, nb, &kb);
  }
  std::vector<double> ta, tb;
  for (int r = 0; r < batches; ++r) {
    ta.push_back(time_batch(a, na, &ka));
    if (b) tb.push_back(time_batch(b, nb, &kb));
  }
  return {summarize(ta), summarize(tb)};
}

// ---------------------------------------------------------------- machine description

std::string cpu_model() {
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  }
  return "unknown";
}

std::string today() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M", std::localtime(&t));
  return buf;
}

std::string exe_dir() {
  char buf[4096];
  const ssize_t len = readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (len <= 0) return ".";
  std::string p(buf, static_cast<std::size_t>(len));
  const auto slash = p.rfind('/');
  return slash == std::string::npos ? "." : p.substr(0, slash);
}

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out;
}

// ---------------------------------------------------------------- rows

struct Row {
  std::string key;    // for the JSON file
  std::string label;  // for the table
  Stats workcell, reference;
  double goal_ratio = 1.5;   // workcell / Pinocchio at most this
  double goal_abs_ns = 0.0;  // and at most this many ns (0: no absolute goal)
};

#ifdef WORKCELL_BENCH_HAVE_PINOCCHIO
// workcell's model as the plain numbers PinocchioReference builds its model from.
workcell_bench::ArmDescription describe(const wc::RobotModel& model) {
  workcell_bench::ArmDescription arm;
  auto copy = [](const auto& m, double* out) { Eigen::Map<Eigen::MatrixXd>(out, m.rows(), m.cols()) = m; };
  for (const wc::Joint& j : model.joints) {
    workcell_bench::ArmDescription::Joint d;
    d.name = j.name;
    copy(j.origin_rotation, d.origin_rotation);
    copy(j.origin_translation, d.origin_translation);
    copy(j.axis, d.axis);
    d.lower = j.lower;
    d.upper = j.upper;
    d.velocity_limit = j.velocity_limit;
    d.effort_limit = j.effort_limit;
    arm.joints.push_back(d);
  }
  for (std::size_t i = 0; i < model.links.size(); ++i) {
    workcell_bench::ArmDescription::Link d;
    d.name = model.link_names[i];
    d.mass = model.links[i].mass;
    copy(model.links[i].com, d.com);
    copy(model.links[i].rotational, d.rotational);
    arm.links.push_back(d);
  }
  for (const wc::Frame& f : model.frames) {
    workcell_bench::ArmDescription::Frame d;
    d.name = f.name;
    d.link = f.link;
    copy(f.placement.matrix(), d.placement);
    arm.frames.push_back(d);
  }
  copy(model.gravity, arm.gravity);
  return arm;
}
#endif

std::string fmt(double v, const char* f) {
  if (std::isnan(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  int batches = 401;
  std::string json_path = exe_dir() + "/bench_core_results.json";
  workcell::Arguments args("bench_core", "the robot model core against Pinocchio, per call (bench/README.md)");
  args.integer("--batches", &batches, 3, 1000000, "timed batches per operation, median taken (default 401)");
  args.text("--json", &json_path, "where the results go (default bench_core_results.json beside the binary)");
  if (auto code = args.parse(argc, argv)) return *code;

  const wc::RobotModel model = wc::load_default_robot_model();
  const std::string tool = model.frames[model.tool_frame].name;
  const int n = model.dof();
  const Inputs in = make_inputs(model);

  wc::RobotData data(model);
  const wc::AnalyticIk ik(model);
  std::vector<wc::IkSolution> ik_solutions;  // solve_all's output, its capacity reused
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(6, n), M = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd tau = Eigen::VectorXd::Zero(n);
  wc::VectorJ q_ik(n);

  std::printf("bench_core: robot model core, workcell_core vs Pinocchio, same robot, same run\n");
  std::printf("machine: %s, %u cores (nproc), %s\n", cpu_model().c_str(), std::thread::hardware_concurrency(),
              today().c_str());
  std::printf("build: GCC %s, Eigen %d.%d.%d, -O3, no -march\n", __VERSION__, EIGEN_WORLD_VERSION,
              EIGEN_MAJOR_VERSION, EIGEN_MINOR_VERSION);
  std::printf("model: %s, %d joints, tool frame '%s'; %d random configurations (seed %llu), %d batches of ~100 us per cell\n",
              model.name.c_str(), n, tool.c_str(), kConfigs, static_cast<unsigned long long>(kSeed), batches);

  // ------------------------------------------------------------ workcell calls
  const CallFn wc_pose = [&](int k) {
    wc::forward_kinematics(model, data, in.q[k]);
    return wc::frame_pose(model, data, model.tool_frame).translation().x();
  };
  const CallFn wc_fk_j = [&](int k) {
    wc::forward_kinematics(model, data, in.q[k]);
    const Eigen::Isometry3d T = wc::frame_pose(model, data, model.tool_frame);
    wc::frame_jacobian(model, data, model.tool_frame, J);
    return T.translation().x() + J(0, 0);
  };
  // IK with the caller's workspace (data) and output vector, as the other rows use `data` and
  // Pinocchio's IK its preallocated Data and buffers. The overloads that construct their own
  // RobotData (and, for solve_all, return a new vector) are timed too, printed under the table.
  const CallFn wc_ik_all = [&](int k) {
    ik.solve_all(in.target[k], data, ik_solutions);
    return ik_solutions.empty() ? 0.0 : ik_solutions.front().q[0] + static_cast<double>(ik_solutions.size());
  };
  const CallFn wc_ik_nearest = [&](int k) {
    return ik.solve_nearest(in.target[k], in.seed[k], data, q_ik) ? q_ik[0] : 0.0;
  };
  const CallFn wc_ik_all_alloc = [&](int k) {
    const std::vector<wc::IkSolution> s = ik.solve_all(in.target[k]);
    return s.empty() ? 0.0 : s.front().q[0] + static_cast<double>(s.size());
  };
  const CallFn wc_ik_nearest_alloc = [&](int k) {
    return ik.solve_nearest(in.target[k], in.seed[k], q_ik) ? q_ik[0] : 0.0;
  };
  const CallFn wc_rnea = [&](int k) {
    wc::rnea(model, data, in.q[k], in.qd[k], in.qdd[k], tau);
    return tau[0];
  };
  const CallFn wc_crba = [&](int k) {
    wc::mass_matrix(model, data, in.q[k], M);
    return M(0, 0);
  };
  const CallFn wc_gravity = [&](int k) {
    wc::gravity_torque(model, data, in.q[k], tau);
    return tau[1];
  };

  // ------------------------------------------------------------ Pinocchio calls
  CallFn pin_pose, pin_fk_j, pin_fk_j_chain, pin_ik, pin_rnea, pin_crba, pin_gravity;
  std::vector<std::string> notes;
  bool models_agree = true;
#ifdef WORKCELL_BENCH_HAVE_PINOCCHIO
  workcell_bench::PinocchioReference pin(describe(model), tool);
  std::printf("reference: Pinocchio %s, model built from workcell's (model/lrmate200id7l.urdf as workcell reads it;\n"
              "  joints %s)\n", pin.version(), pin.joint_types().c_str());
  constexpr int kDlsMaxIterations = 50;
  constexpr double kDlsTolerance = 1e-10, kDlsDamping = 1e-6;
  std::vector<double> pT(16), pJ(6 * static_cast<std::size_t>(n), 0.0), pM(static_cast<std::size_t>(n * n)),
      ptau(static_cast<std::size_t>(n)), pq(static_cast<std::size_t>(n));
  pin_pose = [&](int k) {
    pin.fk_pose(in.q[k].data(), pT.data());
    return pT[12];
  };
  pin_fk_j = [&](int k) {
    pin.fk_jacobian(in.q[k].data(), pT.data(), pJ.data());
    return pT[12] + pJ[0];
  };
  pin_fk_j_chain = [&](int k) {
    pin.fk_jacobian_chain(in.q[k].data(), pT.data(), pJ.data());
    return pT[12] + pJ[0];
  };
  pin_ik = [&](int k) {
    const Eigen::Matrix4d T = in.target[k].matrix();
    return pin.ik_dls(T.data(), in.seed[k].data(), pq.data(), kDlsMaxIterations, kDlsTolerance, kDlsDamping) + pq[0];
  };
  pin_rnea = [&](int k) {
    pin.rnea(in.q[k].data(), in.qd[k].data(), in.qdd[k].data(), ptau.data());
    return ptau[0];
  };
  pin_crba = [&](int k) {
    pin.crba(in.q[k].data(), pM.data());
    return pM[0];
  };
  pin_gravity = [&](int k) {
    pin.gravity(in.q[k].data(), ptau.data());
    return ptau[1];
  };

  // ------------------------------------------------------------ the two models agree?
  {
    double e_pose = 0, e_J = 0, e_tau = 0, e_M = 0, e_g = 0, e_all = 0, e_nearest = 0;
    int ik_all_total = 0, ik_all_missing = 0, nearest_fail = 0, nearest_other = 0, nearest_farther = 0;
    int dls_fail = 0, dls_iterations = 0, dls_other = 0, overloads_differ = 0;
    auto pose_error = [&](const Eigen::VectorXd& q, const Eigen::Isometry3d& target) {
      wc::forward_kinematics(model, data, q);
      return (wc::frame_pose(model, data, model.tool_frame).matrix() - target.matrix()).cwiseAbs().maxCoeff();
    };
    for (int k = 0; k < kConfigs; ++k) {
      wc::forward_kinematics(model, data, in.q[k]);
      const Eigen::Isometry3d T = wc::frame_pose(model, data, model.tool_frame);
      wc::frame_jacobian(model, data, model.tool_frame, J);
      pin.fk_jacobian(in.q[k].data(), pT.data(), pJ.data());
      e_pose = std::max(e_pose, (T.matrix() - Eigen::Map<Eigen::Matrix4d>(pT.data())).cwiseAbs().maxCoeff());
      e_J = std::max(e_J, (J - Eigen::Map<Eigen::MatrixXd>(pJ.data(), 6, n)).cwiseAbs().maxCoeff());
      pin.fk_pose(in.q[k].data(), pT.data());
      e_pose = std::max(e_pose, (T.matrix() - Eigen::Map<Eigen::Matrix4d>(pT.data())).cwiseAbs().maxCoeff());
      pin.fk_jacobian_chain(in.q[k].data(), pT.data(), pJ.data());
      e_pose = std::max(e_pose, (T.matrix() - Eigen::Map<Eigen::Matrix4d>(pT.data())).cwiseAbs().maxCoeff());
      e_J = std::max(e_J, (J - Eigen::Map<Eigen::MatrixXd>(pJ.data(), 6, n)).cwiseAbs().maxCoeff());
      wc::rnea(model, data, in.q[k], in.qd[k], in.qdd[k], tau);
      pin.rnea(in.q[k].data(), in.qd[k].data(), in.qdd[k].data(), ptau.data());
      e_tau = std::max(e_tau, (tau - Eigen::Map<Eigen::VectorXd>(ptau.data(), n)).cwiseAbs().maxCoeff());
      wc::mass_matrix(model, data, in.q[k], M);
      pin.crba(in.q[k].data(), pM.data());
      e_M = std::max(e_M, (M - Eigen::Map<Eigen::MatrixXd>(pM.data(), n, n)).cwiseAbs().maxCoeff());
      wc::gravity_torque(model, data, in.q[k], tau);
      pin.gravity(in.q[k].data(), ptau.data());
      e_g = std::max(e_g, (tau - Eigen::Map<Eigen::VectorXd>(ptau.data(), n)).cwiseAbs().maxCoeff());
      // IK: every solution reaches the target; solve_all contains the configuration the target
      // came from; the nearest solution to the seed is no farther from it than that configuration
      // (it may be another branch where two branches nearly meet, close to a singularity).
      const std::vector<wc::IkSolution> all = ik.solve_all(in.target[k]);
      ik_all_total += static_cast<int>(all.size());
      ik.solve_all(in.target[k], data, ik_solutions);  // the timed overload: the same solutions
      bool same = ik_solutions.size() == all.size();
      for (std::size_t i = 0; same && i < all.size(); ++i) same = ik_solutions[i].q == all[i].q;
      overloads_differ += same ? 0 : 1;
      bool found = false;
      for (const auto& s : all) {
        found = found || (s.q - in.q[k]).cwiseAbs().maxCoeff() < 1e-6;
        e_all = std::max(e_all, pose_error(Eigen::VectorXd(s.q), in.target[k]));
      }
      ik_all_missing += found ? 0 : 1;
      wc::VectorJ q_ws;
      const bool ws_found = ik.solve_nearest(in.target[k], in.seed[k], data, q_ws);
      if (ik.solve_nearest(in.target[k], in.seed[k], q_ik)) {
        overloads_differ += ws_found && q_ws == q_ik ? 0 : 1;
        const Eigen::VectorXd qn(q_ik);
        e_nearest = std::max(e_nearest, pose_error(qn, in.target[k]));
        nearest_other += (qn - in.q[k]).cwiseAbs().maxCoeff() < 1e-6 ? 0 : 1;
        nearest_farther += (qn - in.seed[k]).norm() > (in.q[k] - in.seed[k]).norm() + 1e-9 ? 1 : 0;
      } else {
        ++nearest_fail;
        overloads_differ += ws_found ? 1 : 0;
      }
      const Eigen::Matrix4d Tt = in.target[k].matrix();
      const int it = pin.ik_dls(Tt.data(), in.seed[k].data(), pq.data(), kDlsMaxIterations, kDlsTolerance, kDlsDamping);
      if (it < 0) {
        ++dls_fail;
      } else {
        dls_iterations += it;
        dls_other += (Eigen::Map<Eigen::VectorXd>(pq.data(), n) - in.q[k]).cwiseAbs().maxCoeff() < 1e-6 ? 0 : 1;
      }
    }
    const double tol = 1e-9;
    models_agree = e_pose < tol && e_J < tol && e_tau < tol && e_M < tol && e_g < tol;
    char buf[512];
    std::snprintf(buf, sizeof buf,
                  "agreement with Pinocchio over %d configurations (max |diff|): pose %.1e, J %.1e, tau %.1e N·m, "
                  "M %.1e, G %.1e%s",
                  kConfigs, e_pose, e_J, e_tau, e_M, e_g, models_agree ? "" : "  <-- MISMATCH: the comparison is not like for like");
    notes.push_back(buf);
    std::snprintf(buf, sizeof buf,
                  "IK solve_all: %.2f solutions per pose on average (2*pi turns of joints 4 and 6 included), max pose "
                  "error %.1e, source configuration missing %d times; workspace and allocating overloads differed %d times",
                  static_cast<double>(ik_all_total) / kConfigs, e_all, ik_all_missing, overloads_differ);
    notes.push_back(buf);
    std::snprintf(buf, sizeof buf,
                  "IK solve_nearest (seed = source + U(-%.1f, %.1f) rad per joint): failed %d, max pose error %.1e, "
                  "another branch than the source %d times, farther from the seed than the source %d times",
                  kSeedPerturbation, kSeedPerturbation, nearest_fail, e_nearest, nearest_other, nearest_farther);
    notes.push_back(buf);
    std::snprintf(buf, sizeof buf,
                  "Pinocchio DLS IK (same seeds, stop at |log6 err| < %.0e, damping %.0e, at most %d iterations): "
                  "%.2f iterations on average, %d did not converge, %d converged to another branch than the source",
                  kDlsTolerance, kDlsDamping, kDlsMaxIterations,
                  dls_fail < kConfigs ? static_cast<double>(dls_iterations) / (kConfigs - dls_fail) : NAN, dls_fail,
                  dls_other);
    notes.push_back(buf);
  }
#else
  std::printf("reference: Pinocchio MISSING — its columns are n/a. At configure time: %s\n",
              WORKCELL_BENCH_PINOCCHIO_MISSING);
#endif
  std::fflush(stdout);

  // ------------------------------------------------------------ measure
  std::vector<Row> rows;
  auto run = [&](const char* key, const char* label, const CallFn& a, const CallFn& b, double abs_goal) {
    std::fprintf(stderr, "  timing %s ...\n", label);
    std::fflush(stderr);
    Row r;
    r.key = key;
    r.label = label;
    std::tie(r.workcell, r.reference) = compare(a, b, batches);
    r.goal_abs_ns = abs_goal;
    rows.push_back(r);
  };
  run("fk_pose", "FK + tool pose", wc_pose, pin_pose, 0.0);
  run("fk_jacobian", "FK + tool pose + 6xn Jacobian", wc_fk_j, pin_fk_j, 1000.0);
  run("ik_all", "IK solve_all (ref: DLS IK)", wc_ik_all, pin_ik, 0.0);
  run("ik_nearest", "IK solve_nearest (ref: DLS IK)", wc_ik_nearest, pin_ik, 0.0);
  run("rnea", "RNEA  M qdd + C qd + G", wc_rnea, pin_rnea, 2000.0);
  run("mass_matrix", "M(q)  CRBA", wc_crba, pin_crba, 0.0);
  run("gravity", "G(q)", wc_gravity, pin_gravity, 0.0);
  Stats chain_alt;
#ifdef WORKCELL_BENCH_HAVE_PINOCCHIO
  chain_alt = compare(pin_fk_j_chain, CallFn(), batches).first;
#endif
  const Stats ik_all_alloc = compare(wc_ik_all_alloc, CallFn(), batches).first;
  const Stats ik_nearest_alloc = compare(wc_ik_nearest_alloc, CallFn(), batches).first;

  // ------------------------------------------------------------ table
  std::printf("\n%-32s %13s %14s %7s  %-24s %s\n", "operation", "workcell ns", "Pinocchio ns", "ratio", "goal", "met?");
  std::printf("%s\n", std::string(100, '-').c_str());
  double worst_spread = 0.0;
  for (const Row& r : rows) {
    const double ratio = r.workcell.median / r.reference.median;
    std::string goal = "<= " + fmt(r.goal_ratio, "%.1f") + "x ref";
    bool met = !std::isnan(ratio) && ratio <= r.goal_ratio;
    if (r.goal_abs_ns > 0) {
      goal += ", <= " + fmt(r.goal_abs_ns, "%.0f") + " ns";
      met = met && r.workcell.median <= r.goal_abs_ns;
    }
    const char* verdict = std::isnan(ratio) ? (r.goal_abs_ns > 0 && r.workcell.median <= r.goal_abs_ns ? "abs only: yes" : "n/a")
                                            : (met ? "yes" : "NO");
    std::printf("%-32s %13s %14s %7s  %-24s %s\n", r.label.c_str(), fmt(r.workcell.median, "%.0f").c_str(),
                fmt(r.reference.median, "%.0f").c_str(), fmt(ratio, "%.2f").c_str(), goal.c_str(), verdict);
    for (const Stats* s : {&r.workcell, &r.reference}) {
      if (!std::isnan(s->median)) worst_spread = std::max(worst_spread, (s->q75 - s->q25) / s->median);
    }
  }
  std::printf("%s\n", std::string(100, '-').c_str());
  std::printf("ratio = workcell / Pinocchio (below 1: workcell faster). Medians over %d batches; the widest\n"
              "interquartile range of any cell was %.1f%% of its median.\n",
              batches, 100.0 * worst_spread);
  std::printf("Pinocchio FK+J is computeJointJacobians + updateFramePlacement + getFrameJacobian(LOCAL_WORLD_ALIGNED);\n"
              "computeFrameJacobian(LOCAL_WORLD_ALIGNED) (FK of the frame's chain only, same output) took %s ns.\n"
              "Pinocchio FK + tool pose is forwardKinematics + updateFramePlacement.\n"
              "workcell IK rows use the caller's RobotData (and output vector); the overloads with their own\n"
              "workspace took %s ns (solve_all(target), returning a new vector) and %s ns (solve_nearest(target, seed, q)).\n",
              fmt(chain_alt.median, "%.0f").c_str(), fmt(ik_all_alloc.median, "%.0f").c_str(),
              fmt(ik_nearest_alloc.median, "%.0f").c_str());
  for (const auto& s : notes) std::printf("%s\n", s.c_str());

  // ------------------------------------------------------------ JSON for bench_core_python.py
  std::ofstream js(json_path);
  if (js) {
    js << "{\n  \"date\": \"" << today() << "\",\n  \"cpu\": \"" << json_escape(cpu_model()) << "\",\n"
       << "  \"models_agree\": " << (models_agree ? "true" : "false") << ",\n  \"median_ns\": {\n";
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const Row& r = rows[i];
      js << "    \"" << r.key << "\": {\"workcell\": " << (std::isnan(r.workcell.median) ? std::string("null") : fmt(r.workcell.median, "%.1f"))
         << ", \"pinocchio\": " << (std::isnan(r.reference.median) ? std::string("null") : fmt(r.reference.median, "%.1f"))
         << "}" << (i + 1 < rows.size() ? "," : "") << "\n";
    }
    js << "  },\n  \"pinocchio_frame_jacobian_chain_ns\": "
       << (std::isnan(chain_alt.median) ? std::string("null") : fmt(chain_alt.median, "%.1f")) << "\n}\n";
    std::printf("medians written to %s (read by bench_core_python.py)\n", json_path.c_str());
  } else {
    std::fprintf(stderr, "bench_core: cannot write %s\n", json_path.c_str());
  }
  return 0;
}
