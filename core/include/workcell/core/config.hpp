// One strict reader for every YAML configuration file of the C++ processes: the robot model's
// drive train, the emulator's scenes, the controller's and the calibration files all read through
// it, so they refuse the same things the same way.
//
// The rules: a field that is read and missing, of the wrong kind, not finite or out of range, and a
// field that is present but never read (a misspelt key would otherwise keep its default without a
// word), each throw ConfigError with the message `file:line: field 'a.b': what`.
//
// Use: `Document doc(path); Section s = doc.root(); x = s.number("x"); ...; s.finish();` —
// finish() (called for every section read) is what refuses unknown fields.
#pragma once

#include <yaml-cpp/yaml.h>

#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace workcell::config {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Section;

// A parsed file. Throws ConfigError when it cannot be opened, is not YAML, or its top level is not a
// mapping. Sections keep the document alive.
class Document {
 public:
  explicit Document(const std::string& path);
  // From text instead of a file; `name` stands for the file in messages.
  static Document from_text(const std::string& text, const std::string& name);
  Section root() const;
  const std::string& path() const { return *path_; }

 private:
  Document() = default;
  std::shared_ptr<const std::string> path_;
  YAML::Node root_;
};

// A mapping of fields. Every accessor remembers the key it was asked for; finish() then refuses any
// field never asked for. The optional forms return the default (or nullopt) for a missing or null
// field and still check a present one.
class Section {
 public:
  Section(std::shared_ptr<const std::string> path, YAML::Node node, std::string prefix);

  bool has(const std::string& key) const;

  double number(const std::string& key) const;
  double number(const std::string& key, double fallback) const;
  // A number in [low, high]; the message names the range.
  double number_in(const std::string& key, double low, double high) const;
  double number_in(const std::string& key, double low, double high, double fallback) const;
  int integer(const std::string& key) const;
  int integer(const std::string& key, int fallback) const;
  bool boolean(const std::string& key) const;
  bool boolean(const std::string& key, bool fallback) const;
  std::string text(const std::string& key) const;
  std::string text(const std::string& key, const std::string& fallback) const;
  // One of `choices`; the message lists them.
  std::string choice(const std::string& key, const std::vector<std::string>& choices) const;
  std::string choice(const std::string& key, const std::vector<std::string>& choices,
                     const std::string& fallback) const;
  // A list of finite numbers; `count` < 0 accepts any length.
  std::vector<double> numbers(const std::string& key, int count = -1) const;
  std::optional<std::vector<double>> numbers_if(const std::string& key, int count = -1) const;
  std::vector<std::string> texts(const std::string& key) const;

  Section section(const std::string& key) const;
  std::optional<Section> section_if(const std::string& key) const;
  // A list of mappings (e.g. a scene's bodies); each entry is a Section named `key[i]`.
  std::vector<Section> sections(const std::string& key) const;
  // The keys present, for mappings whose keys are names (e.g. joints by name).
  std::vector<std::string> keys() const;

  // Refuses the first field present and never read.
  void finish() const;

  // Throws ConfigError for `key` of this section (the line of the field if present, else the
  // section's).
  [[noreturn]] void fail(const std::string& key, const std::string& what) const;
  // Throws ConfigError about the section itself.
  [[noreturn]] void fail(const std::string& what) const;

  // The dotted name of `key` in this section, e.g. "limits.velocity".
  std::string name(const std::string& key) const;
  const std::string& file() const { return *path_; }
  int line() const;

 private:
  YAML::Node field(const std::string& key) const;  // defined and not null, or fail()
  std::optional<YAML::Node> optional_field(const std::string& key) const;  // nullopt if missing or null
  double to_number(const YAML::Node& n, const std::string& key) const;
  [[noreturn]] void fail_at(const YAML::Node& at, const std::string& key, const std::string& what) const;

  std::shared_ptr<const std::string> path_;
  YAML::Node node_;
  std::string prefix_;
  std::shared_ptr<std::set<std::string>> read_;
};

}  // namespace workcell::config
