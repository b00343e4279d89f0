#include "workcell/core/config.hpp"

#include <cmath>
#include <sstream>

namespace workcell::config {

namespace {

int line_of(const YAML::Node& n) { return n.IsDefined() && n.Mark().line >= 0 ? n.Mark().line + 1 : 0; }

std::string joined(const std::vector<std::string>& items) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i ? ", " : "") + items[i];
  return out;
}

}  // namespace

Document::Document(const std::string& path) : path_(std::make_shared<const std::string>(path)) {
  try {
    root_ = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw ConfigError(path + ": cannot open the file");
  } catch (const YAML::ParserException& e) {
    throw ConfigError(path + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
  }
  if (!root_.IsMap()) throw ConfigError(path + ": the top level must be a mapping of fields");
}

Document Document::from_text(const std::string& text, const std::string& name) {
  Document d;
  d.path_ = std::make_shared<const std::string>(name);
  try {
    d.root_ = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw ConfigError(name + ":" + std::to_string(e.mark.line + 1) + ": malformed YAML: " + e.msg);
  }
  if (!d.root_.IsMap()) throw ConfigError(name + ": the top level must be a mapping of fields");
  return d;
}

Section Document::root() const { return Section(path_, root_, ""); }

Section::Section(std::shared_ptr<const std::string> path, YAML::Node node, std::string prefix)
    : path_(std::move(path)), node_(std::move(node)), prefix_(std::move(prefix)),
      read_(std::make_shared<std::set<std::string>>()) {}

std::string Section::name(const std::string& key) const { return prefix_.empty() ? key : prefix_ + "." + key; }

int Section::line() const { return line_of(node_); }

void Section::fail_at(const YAML::Node& at, const std::string& key, const std::string& what) const {
  std::ostringstream s;
  s << *path_;
  const int l = line_of(at) ? line_of(at) : line_of(node_);
  if (l) s << ":" << l;
  s << ": ";
  if (!key.empty()) s << "field '" << name(key) << "': ";
  else if (!prefix_.empty()) s << "field '" << prefix_ << "': ";
  s << what;
  throw ConfigError(s.str());
}

void Section::fail(const std::string& key, const std::string& what) const {
  YAML::Node at;
  if (node_.IsMap()) {
    for (const auto& kv : node_) {
      if (kv.first.Scalar() == key) {
        at = kv.first;
        break;
      }
    }
  }
  fail_at(at, key, what);
}

void Section::fail(const std::string& what) const { fail_at(node_, "", what); }

bool Section::has(const std::string& key) const {
  read_->insert(key);
  const YAML::Node n = node_[key];
  return n.IsDefined() && !n.IsNull();
}

std::optional<YAML::Node> Section::optional_field(const std::string& key) const {
  read_->insert(key);
  const YAML::Node n = node_[key];
  if (!n.IsDefined() || n.IsNull()) return std::nullopt;
  return n;
}

YAML::Node Section::field(const std::string& key) const {
  const std::optional<YAML::Node> n = optional_field(key);
  if (!n) fail_at(node_, key, "missing");
  return *n;
}

double Section::to_number(const YAML::Node& n, const std::string& key) const {
  double v = 0.0;
  if (!n.IsScalar()) fail_at(n, key, "must be a number");
  try {
    v = n.as<double>();
  } catch (const YAML::Exception&) {
    fail_at(n, key, "must be a number, got '" + n.Scalar() + "'");
  }
  if (!std::isfinite(v)) fail_at(n, key, "must be finite, got " + n.Scalar());
  return v;
}

double Section::number(const std::string& key) const { return to_number(field(key), key); }

double Section::number(const std::string& key, double fallback) const {
  const std::optional<YAML::Node> n = optional_field(key);
  return n ? to_number(*n, key) : fallback;
}

double Section::number_in(const std::string& key, double low, double high) const {
  const YAML::Node n = field(key);
  const double v = to_number(n, key);
  if (v < low || v > high) {
    std::ostringstream s;
    s << "must lie in [" << low << ", " << high << "], got " << v;
    fail_at(n, key, s.str());
  }
  return v;
}

double Section::number_in(const std::string& key, double low, double high, double fallback) const {
  return has(key) ? number_in(key, low, high) : fallback;
}

int Section::integer(const std::string& key) const {
  const YAML::Node n = field(key);
  long long v = 0;
  if (!n.IsScalar()) fail_at(n, key, "must be an integer");
  try {
    v = n.as<long long>();
  } catch (const YAML::Exception&) {
    fail_at(n, key, "must be an integer, got '" + n.Scalar() + "'");
  }
  if (v < INT32_MIN || v > INT32_MAX) fail_at(n, key, "is out of the integer range");
  return static_cast<int>(v);
}

int Section::integer(const std::string& key, int fallback) const { return has(key) ? integer(key) : fallback; }

bool Section::boolean(const std::string& key) const {
  const YAML::Node n = field(key);
  if (!n.IsScalar()) fail_at(n, key, "must be true or false");
  try {
    return n.as<bool>();
  } catch (const YAML::Exception&) {
    fail_at(n, key, "must be true or false, got '" + n.Scalar() + "'");
  }
}

bool Section::boolean(const std::string& key, bool fallback) const { return has(key) ? boolean(key) : fallback; }

std::string Section::text(const std::string& key) const {
  const YAML::Node n = field(key);
  if (!n.IsScalar()) fail_at(n, key, "must be a string");
  return n.Scalar();
}

std::string Section::text(const std::string& key, const std::string& fallback) const {
  return has(key) ? text(key) : fallback;
}

std::string Section::choice(const std::string& key, const std::vector<std::string>& choices) const {
  const std::string v = text(key);
  for (const auto& c : choices)
    if (c == v) return v;
  fail_at(node_[key], key, "must be one of " + joined(choices) + ", got '" + v + "'");
}

std::string Section::choice(const std::string& key, const std::vector<std::string>& choices,
                            const std::string& fallback) const {
  return has(key) ? choice(key, choices) : fallback;
}

std::vector<double> Section::numbers(const std::string& key, int count) const {
  const YAML::Node n = field(key);
  if (!n.IsSequence() || (count >= 0 && static_cast<int>(n.size()) != count)) {
    const std::string want = count >= 0 ? "a list of " + std::to_string(count) + " numbers" : "a list of numbers";
    fail_at(n, key, "must be " + want + ", got " +
                        (n.IsSequence() ? std::to_string(n.size()) + " entries" : std::string("no list")));
  }
  std::vector<double> out;
  out.reserve(n.size());
  for (size_t i = 0; i < n.size(); ++i) out.push_back(to_number(n[i], key + "[" + std::to_string(i) + "]"));
  return out;
}

std::optional<std::vector<double>> Section::numbers_if(const std::string& key, int count) const {
  if (!has(key)) return std::nullopt;
  return numbers(key, count);
}

std::vector<std::string> Section::texts(const std::string& key) const {
  const YAML::Node n = field(key);
  if (!n.IsSequence()) fail_at(n, key, "must be a list of strings");
  std::vector<std::string> out;
  for (size_t i = 0; i < n.size(); ++i) {
    if (!n[i].IsScalar()) fail_at(n[i], key + "[" + std::to_string(i) + "]", "must be a string");
    out.push_back(n[i].Scalar());
  }
  return out;
}

Section Section::section(const std::string& key) const {
  const YAML::Node n = field(key);
  if (!n.IsMap()) fail_at(n, key, "must be a mapping of fields");
  return Section(path_, n, name(key));
}

std::optional<Section> Section::section_if(const std::string& key) const {
  if (!has(key)) return std::nullopt;
  return section(key);
}

std::vector<Section> Section::sections(const std::string& key) const {
  const YAML::Node n = field(key);
  if (!n.IsSequence()) fail_at(n, key, "must be a list");
  std::vector<Section> out;
  for (size_t i = 0; i < n.size(); ++i) {
    const std::string entry = name(key) + "[" + std::to_string(i) + "]";
    if (!n[i].IsMap()) Section(path_, n[i], entry).fail("must be a mapping of fields");
    out.emplace_back(path_, n[i], entry);
  }
  return out;
}

std::vector<std::string> Section::keys() const {
  std::vector<std::string> out;
  if (!node_.IsMap()) return out;
  for (const auto& kv : node_) out.push_back(kv.first.Scalar());
  return out;
}

void Section::finish() const {
  if (!node_.IsMap()) return;
  for (const auto& kv : node_) {
    const std::string key = kv.first.Scalar();
    if (!read_->count(key)) fail_at(kv.first, key, "unknown field (misspelt?)");
  }
}

}  // namespace workcell::config
