// The strict configuration reader: what it accepts, and that every refusal names file, line and field.
#include "workcell/core/config.hpp"

#include <gtest/gtest.h>

using workcell::config::ConfigError;
using workcell::config::Document;

namespace {

std::string error_of(const std::string& text, void (*read)(const workcell::config::Section&)) {
  try {
    read(Document::from_text(text, "c.yaml").root());
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(Config, ReadsFieldsAndDefaults) {
  const auto doc = Document::from_text("a: 1.5\nn: 3\nflag: true\nname: x\nv: [1, 2, 3]\nsub: {b: 2}\n", "c.yaml");
  const auto root = doc.root();
  EXPECT_DOUBLE_EQ(root.number("a"), 1.5);
  EXPECT_EQ(root.integer("n"), 3);
  EXPECT_TRUE(root.boolean("flag"));
  EXPECT_EQ(root.text("name"), "x");
  EXPECT_EQ(root.numbers("v", 3).size(), 3u);
  EXPECT_DOUBLE_EQ(root.section("sub").number("b"), 2.0);
  EXPECT_DOUBLE_EQ(root.number("absent", 7.0), 7.0);
  root.finish();
}

TEST(Config, RefusesAMisspeltKeyNamingFileLineAndField) {
  const std::string e = error_of("stream_timeout: 0.5\nstream_timout: 0.5\n", [](const auto& s) {
    s.number("stream_timeout", 0.1);
    s.finish();
  });
  EXPECT_EQ(e, "c.yaml:2: field 'stream_timout': unknown field (misspelt?)");
}

TEST(Config, RefusesUnknownKeysOfNestedSections) {
  const std::string e = error_of("limits:\n  velocity: 1\n  accel: 2\n", [](const auto& s) {
    const auto limits = s.section("limits");
    limits.number("velocity");
    limits.finish();
  });
  EXPECT_EQ(e, "c.yaml:3: field 'limits.accel': unknown field (misspelt?)");
}

TEST(Config, RefusesWrongKinds) {
  EXPECT_NE(error_of("a: hello\n", [](const auto& s) { s.number("a"); }).find("c.yaml:1: field 'a': must be a number"),
            std::string::npos);
  EXPECT_NE(error_of("a: .nan\n", [](const auto& s) { s.number("a"); }).find("must be finite"), std::string::npos);
  EXPECT_NE(error_of("a: 2.5\n", [](const auto& s) { s.integer("a"); }).find("must be an integer"), std::string::npos);
  EXPECT_NE(error_of("a: [1, 2]\n", [](const auto& s) { s.numbers("a", 3); }).find("a list of 3 numbers, got 2"),
            std::string::npos);
  EXPECT_NE(error_of("a: [1, x]\n", [](const auto& s) { s.numbers("a"); }).find("field 'a[1]'"), std::string::npos);
  EXPECT_NE(error_of("a: 5\n", [](const auto& s) { s.number_in("a", 0, 1); }).find("must lie in [0, 1], got 5"),
            std::string::npos);
  EXPECT_NE(error_of("m: fast\n", [](const auto& s) { s.choice("m", {"exact", "approx"}); })
                .find("must be one of exact, approx, got 'fast'"),
            std::string::npos);
  EXPECT_EQ(error_of("b: 1\n", [](const auto& s) { s.number("a"); }), "c.yaml:1: field 'a': missing");
}

TEST(Config, NamesEntriesOfLists) {
  const std::string e = error_of("bodies:\n  - {name: a}\n  - {name: b, mas: 2}\n", [](const auto& s) {
    for (const auto& body : s.sections("bodies")) {
      body.text("name");
      body.finish();
    }
  });
  EXPECT_EQ(e, "c.yaml:3: field 'bodies[1].mas': unknown field (misspelt?)");
}

TEST(Config, RefusesMalformedYamlAndMissingFiles) {
  EXPECT_THROW(Document::from_text("a: [1, 2\n", "c.yaml"), ConfigError);
  EXPECT_THROW(Document::from_text("- 1\n- 2\n", "c.yaml"), ConfigError);
  EXPECT_THROW(Document("/nonexistent/config.yaml"), ConfigError);
}
