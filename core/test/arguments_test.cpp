// The checked command-line parser of the C++ processes.
#include "workcell/core/arguments.hpp"

#include <gtest/gtest.h>

namespace {

struct Parsed {
  std::optional<int> code;
  std::string err;
  std::string config = "default.yaml";
  int every = 10;
  double speed = 1.0;
  bool quiet = false;
};

Parsed parse(std::vector<std::string> words) {
  Parsed p;
  workcell::Arguments args("prog", "a test program");
  args.text("--config", &p.config, "configuration");
  args.integer("--status-every", &p.every, 1, 1000, "status period");
  args.number("--max-speed", &p.speed, 0.0, 100.0, "speed-up");
  args.flag("--quiet", &p.quiet, "say less");
  std::vector<char*> argv{const_cast<char*>("prog")};
  for (auto& w : words) argv.push_back(w.data());
  std::ostringstream out, err;
  p.code = args.parse(static_cast<int>(argv.size()), argv.data(), out, err);
  p.err = err.str();
  return p;
}

}  // namespace

TEST(Arguments, ReadsDeclaredOptions) {
  const auto p = parse({"--config", "c.yaml", "--status-every", "5", "--max-speed", "2.5", "--quiet"});
  EXPECT_FALSE(p.code.has_value());
  EXPECT_EQ(p.config, "c.yaml");
  EXPECT_EQ(p.every, 5);
  EXPECT_DOUBLE_EQ(p.speed, 2.5);
  EXPECT_TRUE(p.quiet);
}

TEST(Arguments, RefusesWhatAtoiWouldHaveTakenAsZero) {
  const auto p = parse({"--status-every", "abc"});
  ASSERT_EQ(p.code, 2);
  EXPECT_NE(p.err.find("--status-every 'abc': must be an integer"), std::string::npos) << p.err;
  EXPECT_EQ(parse({"--status-every", "5x"}).code, 2);
  EXPECT_EQ(parse({"--max-speed", "nan"}).code, 2);
}

TEST(Arguments, RefusesOutOfRangeMissingAndUnknown) {
  auto p = parse({"--status-every", "0"});
  EXPECT_EQ(p.code, 2);
  EXPECT_NE(p.err.find("must lie in [1, 1000]"), std::string::npos) << p.err;
  p = parse({"--config"});
  EXPECT_EQ(p.code, 2);
  EXPECT_NE(p.err.find("--config needs a value"), std::string::npos) << p.err;
  p = parse({"--confg", "x"});
  EXPECT_EQ(p.code, 2);
  EXPECT_NE(p.err.find("unknown argument '--confg'"), std::string::npos) << p.err;
  EXPECT_EQ(parse({"--help"}).code, 0);
}
