// One checked command-line parser for the C++ processes (rt_controller, sim_bridge, perception_pcl):
// every option is declared with its target and range, and a value that is not a number, out of its
// range, a missing value or an unknown option ends the program with exit code 2 and a message that
// names the option — never a silent atoi() of "abc" to 0.
//
//   Arguments args("rt_controller", "the 1 kHz controller");
//   args.text("--config", &config_path, "controller configuration (YAML)");
//   args.integer("--status-every", &status_every, 1, 1000, "publish the status every N cycles");
//   if (auto code = args.parse(argc, argv)) return *code;
#pragma once

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

namespace workcell {

class Arguments {
 public:
  Arguments(std::string program, std::string summary) : program_(std::move(program)), summary_(std::move(summary)) {}

  void text(const std::string& name, std::string* target, const std::string& help) {
    add(name, "VALUE", help, [target](const std::string& v, std::string&) {
      *target = v;
      return true;
    });
  }

  // One of `choices`.
  void choice(const std::string& name, std::string* target, std::vector<std::string> choices, const std::string& help) {
    std::string all;
    for (const auto& c : choices) all += (all.empty() ? "" : "|") + c;
    add(name, all, help, [target, choices, all](const std::string& v, std::string& why) {
      for (const auto& c : choices)
        if (c == v) return *target = v, true;
      why = "must be one of " + all;
      return false;
    });
  }

  void number(const std::string& name, double* target, double low, double high, const std::string& help) {
    add(name, "NUMBER", help, [target, low, high](const std::string& v, std::string& why) {
      char* end = nullptr;
      errno = 0;
      const double x = std::strtod(v.c_str(), &end);
      if (v.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(x)) return why = "must be a number", false;
      if (x < low || x > high) return why = range(low, high), false;
      *target = x;
      return true;
    });
  }

  void integer(const std::string& name, int* target, long low, long high, const std::string& help) {
    add(name, "INTEGER", help, [target, low, high](const std::string& v, std::string& why) {
      char* end = nullptr;
      errno = 0;
      const long x = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || errno == ERANGE) return why = "must be an integer", false;
      if (x < low || x > high) return why = range(static_cast<double>(low), static_cast<double>(high)), false;
      *target = static_cast<int>(x);
      return true;
    });
  }

  // An option without a value.
  void flag(const std::string& name, bool* target, const std::string& help) {
    options_.push_back({name, "", help, true, [target](const std::string&, std::string&) { return *target = true, true; }});
  }

  // nullopt to go on; otherwise the exit code after --help (0) or a refused argument (2).
  std::optional<int> parse(int argc, char** argv, std::ostream& out = std::cout, std::ostream& err = std::cerr) const {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "-h" || a == "--help") {
        usage(out);
        return 0;
      }
      const Option* o = find(a);
      if (!o) return refuse(err, "unknown argument '" + a + "'");
      std::string value, why;
      if (!o->is_flag) {
        if (i + 1 >= argc) return refuse(err, a + " needs a value (" + o->metavar + ")");
        value = argv[++i];
      }
      if (!o->apply(value, why)) return refuse(err, a + " '" + value + "': " + why);
    }
    return std::nullopt;
  }

  void usage(std::ostream& os) const {
    os << "usage: " << program_ << " [options]\n" << summary_ << "\n\noptions:\n";
    for (const auto& o : options_) os << "  " << o.name << (o.is_flag ? "" : " " + o.metavar) << "\n      " << o.help << "\n";
    os << "  -h, --help\n      this text\n";
  }

 private:
  using Apply = std::function<bool(const std::string&, std::string&)>;
  struct Option {
    std::string name, metavar, help;
    bool is_flag;
    Apply apply;
  };

  static std::string range(double low, double high) {
    std::ostringstream s;
    s << "must lie in [" << low << ", " << high << "]";
    return s.str();
  }

  void add(const std::string& name, const std::string& metavar, const std::string& help, Apply apply) {
    options_.push_back({name, metavar, help, false, std::move(apply)});
  }

  const Option* find(const std::string& name) const {
    for (const auto& o : options_)
      if (o.name == name) return &o;
    return nullptr;
  }

  int refuse(std::ostream& err, const std::string& what) const {
    err << program_ << ": " << what << "\n";
    usage(err);
    return 2;
  }

  std::string program_, summary_;
  std::vector<Option> options_;
};

}  // namespace workcell
