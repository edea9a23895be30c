// The discretised pose space (method/exemplar.md §1-2).
//
// Presets (degrees; "min..max/values"):
//  reference  Table A.1 as read in method/exemplar.md §1:
//             phi_t 75..90/3, theta_t 80..100/3, psi_t -180..157.5/16,
//             phi_h -30..0/2, psi_h -30..30/3, phi_s -45..144/8,
//             theta_s 15..148/8, psi_s -80..100/9, theta_e 0..140/6;
//             rules: A.1 as printed (line 1 theta_s <= 1.5 theta_e + 310
//             cannot bind; line 2 only where psi_s > 40; line 3 always).
//  default    psi_t -180..157.5/16, phi_t = theta_t = 90, head 0/0,
//             phi_s -45..144/4 (step 63), theta_s 15..147/5 (step 33, the
//             A.1 range less 1 degree to keep a round step),
//             psi_s -80..100/5 (step 45), theta_e 0..140/3 (step 70);
//             rules: line 1 guessed as theta_s <= 310 - 1.5 theta_e,
//             lines 2 and 3 as printed.
//  tiny       psi_t -180..135/8 (step 45), phi_t = theta_t = 90, head 0/0,
//             phi_s -45..135/3 (step 90), theta_s 20..140/3 (step 60),
//             psi_s -35..55/3 (step 45), theta_e 0..120/3 (step 60); the
//             default's rules (each of them binds on this grid).
//
// Product structure. Every filter depends on the angles relative to the
// torso only, so the torso angles (phi_t, theta_t, psi_t) multiply the
// count. Each tested collision pair of sq::CollisionChecker belongs to one
// of the groups torso+neck (T), head (H), left arm (L), right arm (R):
// T-H pairs depend on the head config, T-L / L-L pairs on the left arm, H-L
// on (head, left arm), L-R on both arms. The arm rules depend on one arm.
// All single-arm and head tests are made once per configuration and the
// arm-arm test once per pair of arms that pass them (a bit matrix), so the
// count Σ_h Σ_{l valid for h} |{r valid for h, no l-r collision}| is exact,
// also for "reference" (6 x 3456^2 pose pairs, no approximation). The
// collision tests are made with the torso upright at the origin; for other
// torso angles the relative part transforms are the same up to rounding.
#include "mvpose/exemplar/pose_space.h"

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "mvpose/sq/collision.h"
#include "mvpose/sq/kinematics.h"

namespace mvpose::exemplar {
namespace {

using nlohmann::json;
namespace pi = sq::pose_index;

constexpr double kDegToRad = std::numbers::pi / 180.0;
constexpr double kRadToDeg = 180.0 / std::numbers::pi;
// Grid values are computed in floating point; a rule that holds with
// equality on the grid (e.g. theta_s = 60 at psi_s = 100 for line 2) must
// not be decided by rounding.
constexpr double kRuleToleranceDeg = 1e-9;

// Angle i of the key is entry 3 + i of the pose vector (pose_index), theta_h
// included as a one-value grid at kFixedHeadTheta.
constexpr std::array<int, PoseSpace::kNumAngles> kPoseIndexOfAngle = {3, 4,  5,  6,  7,  8,  9,
                                                                      10, 11, 12, 13, 14, 15, 16};

constexpr const char* kGridNames[9] = {"torso_phi",      "torso_theta",    "torso_psi",
                                       "head_phi",       "head_psi",       "shoulder_phi",
                                       "shoulder_theta", "shoulder_psi",   "elbow"};

AngleGrid Grid(double min_deg, double max_deg, int values) {
  AngleGrid g;
  g.min_deg = min_deg;
  g.max_deg = max_deg;
  g.values = values;
  return g;
}

ArmRule Rule(std::string name, double c_phi, double c_theta, double c_psi, double c_elbow,
             double constant, double if_psi_above = -std::numeric_limits<double>::infinity()) {
  ArmRule r;
  r.name = std::move(name);
  r.c_phi = c_phi;
  r.c_theta = c_theta;
  r.c_psi = c_psi;
  r.c_elbow = c_elbow;
  r.constant = constant;
  r.if_psi_above_deg = if_psi_above;
  return r;
}

std::array<const AngleGrid*, 9> GridsOf(const PoseSpaceOptions& o) {
  return {&o.torso_phi,    &o.torso_theta,    &o.torso_psi,    &o.head_phi, &o.head_psi,
          &o.shoulder_phi, &o.shoulder_theta, &o.shoulder_psi, &o.elbow};
}
std::array<AngleGrid*, 9> GridsOf(PoseSpaceOptions& o) {
  return {&o.torso_phi,    &o.torso_theta,    &o.torso_psi,    &o.head_phi, &o.head_psi,
          &o.shoulder_phi, &o.shoulder_theta, &o.shoulder_psi, &o.elbow};
}

// Grid group (0..8 as in kGridNames) of each of the 14 angles; -1 for theta_h.
constexpr std::array<int, PoseSpace::kNumAngles> kGroupOfAngle = {0, 1, 2, 3, -1, 4, 5,
                                                                  6, 7, 8, 5, 6, 7, 8};

bool RuleHolds(const ArmRule& r, double phi, double theta, double psi, double elbow) {
  if (!(psi > r.if_psi_above_deg)) return true;
  const double v = r.c_phi * phi + r.c_theta * theta + r.c_psi * psi + r.c_elbow * elbow + r.constant;
  return v >= -kRuleToleranceDeg;
}

// A bit set over arm configurations.
struct Bits {
  std::vector<std::uint64_t> w;
  Bits() = default;
  explicit Bits(std::size_t n) : w((n + 63) / 64, 0) {}
  void Set(std::size_t i) { w[i >> 6] |= std::uint64_t{1} << (i & 63); }
  bool Get(std::size_t i) const { return (w[i >> 6] >> (i & 63)) & 1; }
};

[[noreturn]] void JsonFail(std::string_view source, const std::string& path, const std::string& what) {
  std::string msg(source);
  msg += ": ";
  if (!path.empty()) msg += path + ": ";
  msg += what;
  throw std::runtime_error(msg);
}

const json& Field(const json& j, const char* name, std::string_view source, const std::string& path) {
  const auto it = j.find(name);
  if (it == j.end()) JsonFail(source, path.empty() ? name : path + "." + name, "missing");
  return *it;
}

double Number(const json& j, const char* name, std::string_view source, const std::string& path) {
  const json& v = Field(j, name, source, path);
  if (!v.is_number()) JsonFail(source, path.empty() ? name : path + "." + name, "expected a number, got " + v.dump());
  return v.get<double>();
}

void CheckKeys(const json& j, std::initializer_list<const char*> keys, std::string_view source,
               const std::string& path) {
  if (!j.is_object()) JsonFail(source, path, "expected an object, got " + j.dump());
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool known = false;
    for (const char* k : keys) known = known || it.key() == k;
    if (!known) JsonFail(source, path.empty() ? it.key() : path + "." + it.key(), "unknown field");
  }
}

}  // namespace

// ---------------------------------------------------------------------------
// Options

double AngleGrid::ValueRad(int i) const {
  if (values <= 1) return min_deg * kDegToRad;
  return (min_deg + (max_deg - min_deg) * static_cast<double>(i) / static_cast<double>(values - 1)) *
         kDegToRad;
}

std::vector<ArmRule> PoseSpaceOptions::ReferenceArmRules() {
  return {Rule("A.1 line 1 (as printed): theta_s <= 1.5 theta_e + 310", 0, -1, 0, 1.5, 310),
          Rule("A.1 line 2: theta_s <= -0.5 psi_s + 110 if psi_s > 40", 0, -1, -0.5, 0, 110, 40),
          Rule("A.1 line 3: phi_s >= 3 psi_s - 160", 1, 0, -3, 0, 160)};
}

std::vector<ArmRule> PoseSpaceOptions::GuessedArmRules() {
  std::vector<ArmRule> rules = ReferenceArmRules();
  rules[0] = Rule("A.1 line 1 (guessed): theta_s <= 310 - 1.5 theta_e", 0, -1, 0, -1.5, 310);
  return rules;
}

PoseSpaceOptions PoseSpaceOptions::Preset(const std::string& name) {
  PoseSpaceOptions o;
  o.preset = name;
  if (name == "reference") {
    o.torso_phi = Grid(75, 90, 3);
    o.torso_theta = Grid(80, 100, 3);
    o.torso_psi = Grid(-180, 157.5, 16);
    o.head_phi = Grid(-30, 0, 2);
    o.head_psi = Grid(-30, 30, 3);
    o.shoulder_phi = Grid(-45, 144, 8);
    o.shoulder_theta = Grid(15, 148, 8);
    o.shoulder_psi = Grid(-80, 100, 9);
    o.elbow = Grid(0, 140, 6);
    o.arm_rules = ReferenceArmRules();
  } else if (name == "default") {
    o.torso_phi = Grid(90, 90, 1);
    o.torso_theta = Grid(90, 90, 1);
    o.torso_psi = Grid(-180, 157.5, 16);
    o.head_phi = Grid(0, 0, 1);
    o.head_psi = Grid(0, 0, 1);
    o.shoulder_phi = Grid(-45, 144, 4);
    o.shoulder_theta = Grid(15, 147, 5);
    o.shoulder_psi = Grid(-80, 100, 5);
    o.elbow = Grid(0, 140, 3);
    o.arm_rules = GuessedArmRules();
  } else if (name == "tiny") {
    o.torso_phi = Grid(90, 90, 1);
    o.torso_theta = Grid(90, 90, 1);
    o.torso_psi = Grid(-180, 135, 8);
    o.head_phi = Grid(0, 0, 1);
    o.head_psi = Grid(0, 0, 1);
    o.shoulder_phi = Grid(-45, 135, 3);
    o.shoulder_theta = Grid(20, 140, 3);
    o.shoulder_psi = Grid(-35, 55, 3);
    o.elbow = Grid(0, 120, 3);
    o.arm_rules = GuessedArmRules();
  } else {
    throw std::invalid_argument("PoseSpaceOptions::Preset: unknown preset \"" + name +
                                "\" (expected \"tiny\", \"default\" or \"reference\")");
  }
  return o;
}

bool PoseSpaceOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  const auto grids = GridsOf(*this);
  long double raw = 1;
  for (int g = 0; g < 9; ++g) {
    const AngleGrid& a = *grids[g];
    const std::string n = kGridNames[g];
    if (a.values < 1 || a.values > 255) return fail(n + ".values = " + std::to_string(a.values) + ", expected 1..255");
    if (!std::isfinite(a.min_deg) || !std::isfinite(a.max_deg)) return fail(n + ": min_deg and max_deg must be finite");
    if (a.values > 1 && !(a.max_deg > a.min_deg)) return fail(n + ": expected max_deg > min_deg for more than one value");
    if (a.values == 1 && a.max_deg < a.min_deg) return fail(n + ": expected max_deg >= min_deg");
    raw *= (g >= 5 ? static_cast<long double>(a.values) * a.values : a.values);
  }
  if (torso_psi.values > 1 && torso_psi.max_deg - torso_psi.min_deg >= 360.0 - 1e-9) {
    return fail("torso_psi: the grid must span less than a full turn (values at both ends of 360 degrees coincide)");
  }
  if (raw >= 9.2e18L) return fail("the Cartesian product of the grids exceeds 2^63 poses");
  for (std::size_t i = 0; i < arm_rules.size(); ++i) {
    const ArmRule& r = arm_rules[i];
    if (!std::isfinite(r.c_phi) || !std::isfinite(r.c_theta) || !std::isfinite(r.c_psi) ||
        !std::isfinite(r.c_elbow) || !std::isfinite(r.constant) || std::isnan(r.if_psi_above_deg)) {
      return fail("arm_rules[" + std::to_string(i) + "] (" + r.name + "): coefficients must be finite");
    }
  }
  if (!(collision_margin >= 0.0 && collision_margin < 1.0)) return fail("collision_margin must be in [0, 1)");
  if (!(collision_spacing > 0.0 && std::isfinite(collision_spacing))) return fail("collision_spacing must be > 0");
  if (preset.empty()) return fail("preset must not be empty (use \"custom\")");
  return true;
}

std::string PoseSpaceOptions::ToJson() const {
  json j;
  j["format"] = "mvpose.pose_space";
  j["version"] = 1;
  j["preset"] = preset;
  const auto grids = GridsOf(*this);
  for (int g = 0; g < 9; ++g) {
    j[kGridNames[g]] = {{"min_deg", grids[g]->min_deg}, {"max_deg", grids[g]->max_deg}, {"values", grids[g]->values}};
  }
  json rules = json::array();
  for (const ArmRule& r : arm_rules) {
    json jr = {{"name", r.name},       {"c_phi", r.c_phi},     {"c_theta", r.c_theta},
               {"c_psi", r.c_psi},     {"c_elbow", r.c_elbow}, {"constant", r.constant}};
    // JSON has no infinity: null means "always".
    jr["if_psi_above_deg"] = std::isfinite(r.if_psi_above_deg) ? json(r.if_psi_above_deg) : json(nullptr);
    rules.push_back(jr);
  }
  j["arm_rules"] = rules;
  j["collision_filter"] = collision_filter;
  j["collision_margin"] = collision_margin;
  j["collision_spacing"] = collision_spacing;
  return j.dump(2);
}

PoseSpaceOptions PoseSpaceOptions::FromJson(std::string_view text, std::string_view source) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    JsonFail(source, "", std::string("not valid JSON: ") + e.what());
  }
  CheckKeys(j,
            {"format", "version", "preset", "torso_phi", "torso_theta", "torso_psi", "head_phi",
             "head_psi", "shoulder_phi", "shoulder_theta", "shoulder_psi", "elbow", "arm_rules",
             "collision_filter", "collision_margin", "collision_spacing"},
            source, "");
  const json& format = Field(j, "format", source, "");
  if (format != "mvpose.pose_space") JsonFail(source, "format", "expected \"mvpose.pose_space\", got " + format.dump());
  const json& version = Field(j, "version", source, "");
  if (version != 1) JsonFail(source, "version", "expected 1, got " + version.dump());
  PoseSpaceOptions o;
  const json& preset = Field(j, "preset", source, "");
  if (!preset.is_string()) JsonFail(source, "preset", "expected a string, got " + preset.dump());
  o.preset = preset.get<std::string>();
  auto grids = GridsOf(o);
  for (int g = 0; g < 9; ++g) {
    const std::string path = kGridNames[g];
    const json& jg = Field(j, kGridNames[g], source, "");
    CheckKeys(jg, {"min_deg", "max_deg", "values"}, source, path);
    grids[g]->min_deg = Number(jg, "min_deg", source, path);
    grids[g]->max_deg = Number(jg, "max_deg", source, path);
    const json& v = Field(jg, "values", source, path);
    if (!v.is_number_integer()) JsonFail(source, path + ".values", "expected an integer, got " + v.dump());
    grids[g]->values = v.get<int>();
  }
  const json& rules = Field(j, "arm_rules", source, "");
  if (!rules.is_array()) JsonFail(source, "arm_rules", "expected an array, got " + rules.dump());
  for (std::size_t i = 0; i < rules.size(); ++i) {
    const std::string path = "arm_rules[" + std::to_string(i) + "]";
    const json& jr = rules[i];
    CheckKeys(jr, {"name", "c_phi", "c_theta", "c_psi", "c_elbow", "constant", "if_psi_above_deg"}, source, path);
    ArmRule r;
    const json& name = Field(jr, "name", source, path);
    if (!name.is_string()) JsonFail(source, path + ".name", "expected a string");
    r.name = name.get<std::string>();
    r.c_phi = Number(jr, "c_phi", source, path);
    r.c_theta = Number(jr, "c_theta", source, path);
    r.c_psi = Number(jr, "c_psi", source, path);
    r.c_elbow = Number(jr, "c_elbow", source, path);
    r.constant = Number(jr, "constant", source, path);
    const json& above = Field(jr, "if_psi_above_deg", source, path);
    if (above.is_null()) {
      r.if_psi_above_deg = -std::numeric_limits<double>::infinity();
    } else if (above.is_number()) {
      r.if_psi_above_deg = above.get<double>();
    } else {
      JsonFail(source, path + ".if_psi_above_deg", "expected a number or null (always), got " + above.dump());
    }
    o.arm_rules.push_back(std::move(r));
  }
  const json& filter = Field(j, "collision_filter", source, "");
  if (!filter.is_boolean()) JsonFail(source, "collision_filter", "expected true or false, got " + filter.dump());
  o.collision_filter = filter.get<bool>();
  o.collision_margin = Number(j, "collision_margin", source, "");
  o.collision_spacing = Number(j, "collision_spacing", source, "");
  std::string why;
  if (!o.IsValid(&why)) JsonFail(source, "", "invalid pose space options: " + why);
  return o;
}

std::string PoseSpace::Report::ToString() const {
  std::ostringstream s;
  s << "pose space: raw " << raw << ", rejected by rules " << rejected_by_rules
    << ", rejected by collision " << rejected_by_collision << ", allowable " << allowable << "\n";
  s << "  arm configurations: " << arm_configs << ", allowed by the rules " << arm_configs_allowed << "\n";
  for (const auto& [name, n] : arm_configs_rejected_by_rule) s << "    violate " << name << ": " << n << "\n";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "  %.3f s", seconds);
  s << buf;
  return s.str();
}

// ---------------------------------------------------------------------------
// PoseSpace

// Per-configuration filter results (see the file comment).
struct Filters {
  int na = 0, nh = 0;
  std::vector<std::uint64_t> rule_violations;  // per rule
  std::uint64_t arm_rule_ok = 0;
  std::vector<std::uint8_t> rule_ok;       // [arm]
  std::vector<Bits> valid_left, valid_right;  // [head]: rules + single-arm + head-arm + head ok
  std::vector<Bits> lr_collide;              // [left arm]: bits over right arms
};

struct PoseSpace::Impl {
  PoseSpaceOptions options;
  sq::BodyShape shape;
  std::array<AngleGrid, kNumAngles> grids;  // per key angle
  std::array<AngleGrid, 9> g;               // per grid group (kGridNames)
  std::array<std::uint64_t, kNumAngles> stride{};
  std::uint64_t raw = 0;
  int na = 0, nh = 0, nt = 0;  // arm, head, torso configurations
  std::unique_ptr<sq::CollisionChecker> checker;

  mutable std::once_flag filters_once;
  mutable Filters filters;

  // Arm configuration index -> (phi, theta, psi, elbow) indices.
  std::array<int, 4> ArmDigits(int a) const {
    std::array<int, 4> d{};
    for (int k = 3; k >= 0; --k) {
      const int n = g[5 + k].values;
      d[k] = a % n;
      a /= n;
    }
    return d;
  }
  const Filters& GetFilters(const std::function<void(std::uint64_t, std::uint64_t)>* progress,
                            std::uint64_t total_work) const;
  void ComputeFilters(const std::function<void(std::uint64_t, std::uint64_t)>* progress,
                      std::uint64_t total_work) const;
  // Allowable (t-independent) (h, l, r) count restricted to index subsets.
  std::uint64_t CountPattern(const std::vector<std::uint8_t>* head_sel, const Bits* arm_sel) const;
};

const std::array<int, PoseSpace::kNumAngles>& PoseSpace::PoseIndexOfAngle() { return kPoseIndexOfAngle; }

PoseSpace::PoseSpace(const PoseSpaceOptions& options, const sq::BodyShape& shape)
    : impl_(std::make_unique<Impl>()) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("PoseSpace: invalid options: " + why);
  if (!shape.IsValid(&why)) throw std::invalid_argument("PoseSpace: invalid shape: " + why);
  Impl& m = *impl_;
  m.options = options;
  m.shape = shape;
  const auto grids = GridsOf(m.options);
  for (int i = 0; i < 9; ++i) m.g[i] = *grids[i];
  for (int i = 0; i < kNumAngles; ++i) {
    m.grids[i] = kGroupOfAngle[i] >= 0 ? *grids[kGroupOfAngle[i]]
                                       : AngleGrid{sq::kFixedHeadTheta * kRadToDeg, sq::kFixedHeadTheta * kRadToDeg, 1};
  }
  m.stride[kNumAngles - 1] = 1;
  for (int i = kNumAngles - 2; i >= 0; --i) m.stride[i] = m.stride[i + 1] * m.grids[i + 1].values;
  m.raw = m.stride[0] * m.grids[0].values;
  m.na = m.g[5].values * m.g[6].values * m.g[7].values * m.g[8].values;
  m.nh = m.g[3].values * m.g[4].values;
  m.nt = m.g[0].values * m.g[1].values * m.g[2].values;
  if (m.options.collision_filter) {
    sq::CollisionOptions co;
    co.margin = m.options.collision_margin;
    co.spacing = m.options.collision_spacing;
    m.checker = std::make_unique<sq::CollisionChecker>(shape, co);
  }
}

PoseSpace::~PoseSpace() = default;
PoseSpace::PoseSpace(PoseSpace&&) noexcept = default;
PoseSpace& PoseSpace::operator=(PoseSpace&&) noexcept = default;

const PoseSpaceOptions& PoseSpace::options() const { return impl_->options; }
const sq::BodyShape& PoseSpace::shape() const { return impl_->shape; }
const AngleGrid& PoseSpace::Grid(int angle) const {
  if (angle < 0 || angle >= kNumAngles) throw std::out_of_range("PoseSpace::Grid: angle " + std::to_string(angle));
  return impl_->grids[angle];
}
std::uint64_t PoseSpace::RawSize() const { return impl_->raw; }

std::uint64_t PoseSpace::Encode(const Indices& idx) const {
  std::uint64_t key = 0;
  for (int i = 0; i < kNumAngles; ++i) {
    if (idx[i] >= impl_->grids[i].values) {
      throw std::out_of_range("PoseSpace::Encode: index " + std::to_string(idx[i]) + " of angle " +
                              std::to_string(i) + " >= " + std::to_string(impl_->grids[i].values));
    }
    key += idx[i] * impl_->stride[i];
  }
  return key;
}

PoseSpace::Indices PoseSpace::Decode(std::uint64_t key) const {
  if (key >= impl_->raw) {
    throw std::out_of_range("PoseSpace::Decode: key " + std::to_string(key) + " >= raw size " +
                            std::to_string(impl_->raw));
  }
  Indices idx{};
  for (int i = kNumAngles - 1; i >= 0; --i) {
    const std::uint64_t n = static_cast<std::uint64_t>(impl_->grids[i].values);
    idx[i] = static_cast<std::uint8_t>(key % n);
    key /= n;
  }
  return idx;
}

sq::UpperBodyPose PoseSpace::PoseOf(std::uint64_t key) const {
  const Indices idx = Decode(key);
  sq::UpperBodyPose pose = sq::UpperBodyPose::Canonical();
  for (int i = 0; i < kNumAngles; ++i) pose[kPoseIndexOfAngle[i]] = impl_->grids[i].ValueRad(idx[i]);
  pose[pi::kHeadTheta] = sq::kFixedHeadTheta;
  return pose;
}

namespace {
int Nearest(const AngleGrid& g, double a) {
  int best = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (int i = 0; i < g.values; ++i) {
    const double d = std::abs(sq::WrapAngle(a - g.ValueRad(i)));
    if (d < best_d - 1e-12) {
      best_d = d;
      best = i;
    }
  }
  return best;
}
}  // namespace

std::uint64_t PoseSpace::Snap(const sq::UpperBodyPose& pose_exemplar_frame) const {
  if (!pose_exemplar_frame.IsFinite()) throw std::invalid_argument("PoseSpace::Snap: pose is not finite");
  sq::UpperBodyPose p = pose_exemplar_frame;
  p.Canonicalize();
  Indices idx{};
  for (int i = 0; i < kNumAngles; ++i) idx[i] = static_cast<std::uint8_t>(Nearest(impl_->grids[i], p[kPoseIndexOfAngle[i]]));
  return Encode(idx);
}

std::uint64_t PoseSpace::ShiftHeading(std::uint64_t key, double delta_rad) const {
  if (!std::isfinite(delta_rad)) throw std::invalid_argument("PoseSpace::ShiftHeading: delta_rad is not finite");
  Indices idx = Decode(key);
  const AngleGrid& g = impl_->grids[2];
  idx[2] = static_cast<std::uint8_t>(Nearest(g, g.ValueRad(idx[2]) + delta_rad));
  return Encode(idx);
}

bool PoseSpace::ArmAllowedByRules(double phi_s, double theta_s, double psi_s, double theta_e,
                                  int* rejecting_rule) const {
  const auto& rules = impl_->options.arm_rules;
  for (std::size_t i = 0; i < rules.size(); ++i) {
    if (!RuleHolds(rules[i], phi_s * kRadToDeg, theta_s * kRadToDeg, psi_s * kRadToDeg, theta_e * kRadToDeg)) {
      if (rejecting_rule) *rejecting_rule = static_cast<int>(i);
      return false;
    }
  }
  if (rejecting_rule) *rejecting_rule = -1;
  return true;
}

// ---------------------------------------------------------------------------
// Filters

const Filters& PoseSpace::Impl::GetFilters(const std::function<void(std::uint64_t, std::uint64_t)>* progress,
                                           std::uint64_t total_work) const {
  std::call_once(filters_once, [&] { ComputeFilters(progress, total_work); });
  return filters;
}

void PoseSpace::Impl::ComputeFilters(const std::function<void(std::uint64_t, std::uint64_t)>* progress,
                                     std::uint64_t total_work) const {
  Filters& f = filters;
  f.na = na;
  f.nh = nh;
  const auto& rules = options.arm_rules;
  f.rule_violations.assign(rules.size(), 0);
  f.rule_ok.assign(na, 0);
  for (int a = 0; a < na; ++a) {
    const auto d = ArmDigits(a);
    const double phi = g[5].ValueRad(d[0]) * kRadToDeg, theta = g[6].ValueRad(d[1]) * kRadToDeg;
    const double psi = g[7].ValueRad(d[2]) * kRadToDeg, elbow = g[8].ValueRad(d[3]) * kRadToDeg;
    bool ok = true;
    for (std::size_t r = 0; r < rules.size(); ++r) {
      if (!RuleHolds(rules[r], phi, theta, psi, elbow)) {
        ++f.rule_violations[r];
        ok = false;
      }
    }
    f.rule_ok[a] = ok;
    f.arm_rule_ok += ok;
  }

  // Part-group of each upper-body part: 0 torso/neck, 1 head, 2 left arm, 3 right arm.
  auto group = [](int part) { return part <= 1 ? 0 : part == 2 ? 1 : part <= 5 ? 2 : 3; };
  std::vector<std::pair<int, int>> pairs_by_kind[4][4];
  if (checker) {
    for (const auto& [a, b] : checker->TestedPairs()) {
      const int ia = static_cast<int>(a), ib = static_cast<int>(b);
      if (ia >= sq::kNumUpperBodyParts || ib >= sq::kNumUpperBodyParts) continue;
      int ga = group(ia), gb = group(ib);
      if (ga > gb) std::swap(ga, gb);
      pairs_by_kind[ga][gb].emplace_back(ia, ib);
    }
  }
  // The reference body: upright torso at the origin.
  const sq::PosedBody base = sq::PoseBody(shape, sq::UpperBodyPose::Canonical());
  auto collides = [&](const sq::PosedBody& body, const std::vector<std::pair<int, int>>& pairs) {
    for (const auto& [a, b] : pairs) {
      if (checker->PairCollides(body, static_cast<sq::Part>(a), static_cast<sq::Part>(b))) return true;
    }
    return false;
  };

  // Arm primitives per configuration (left parts 3..5, right parts 6..8).
  std::vector<std::array<Eigen::Isometry3d, 6>> arm_prims(checker ? na : 0);
  std::vector<std::uint8_t> single_left(na, 0), single_right(na, 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, na), [&](const tbb::blocked_range<int>& range) {
    for (int a = range.begin(); a < range.end(); ++a) {
      if (!f.rule_ok[a]) continue;
      if (!checker) {
        single_left[a] = single_right[a] = 1;
        continue;
      }
      const auto d = ArmDigits(a);
      sq::UpperBodyPose pose = sq::UpperBodyPose::Canonical();
      for (int k = 0; k < 4; ++k) {
        const double v = g[5 + k].ValueRad(d[k]);
        pose[pi::kLeftShoulderPhi + k] = v;
        pose[pi::kRightShoulderPhi + k] = v;
      }
      const sq::PosedBody body = sq::PoseBody(shape, pose);
      for (int k = 0; k < 6; ++k) arm_prims[a][k] = body.world_from_primitive[3 + k];
      single_left[a] = !collides(body, pairs_by_kind[0][2]) && !collides(body, pairs_by_kind[2][2]);
      single_right[a] = !collides(body, pairs_by_kind[0][3]) && !collides(body, pairs_by_kind[3][3]);
    }
  });

  // Heads: head-torso, then head-arm.
  f.valid_left.assign(nh, Bits(na));
  f.valid_right.assign(nh, Bits(na));
  for (int h = 0; h < nh; ++h) {
    sq::UpperBodyPose pose = sq::UpperBodyPose::Canonical();
    pose[pi::kHeadPhi] = g[3].ValueRad(h / g[4].values);
    pose[pi::kHeadPsi] = g[4].ValueRad(h % g[4].values);
    sq::PosedBody body = sq::PoseBody(shape, pose);
    if (checker && collides(body, pairs_by_kind[0][1])) continue;
    for (int a = 0; a < na; ++a) {
      if (!single_left[a] && !single_right[a]) continue;
      if (checker) {
        for (int k = 0; k < 6; ++k) body.world_from_primitive[3 + k] = arm_prims[a][k];
      }
      if (single_left[a] && (!checker || !collides(body, pairs_by_kind[1][2]))) f.valid_left[h].Set(a);
      if (single_right[a] && (!checker || !collides(body, pairs_by_kind[1][3]))) f.valid_right[h].Set(a);
    }
  }

  // Arm-arm collisions for arms that pass their single-arm tests.
  f.lr_collide.assign(checker ? na : 0, Bits(na));
  std::atomic<std::uint64_t> done{0};
  std::mutex progress_mutex;
  if (checker && !pairs_by_kind[2][3].empty()) {
    tbb::parallel_for(tbb::blocked_range<int>(0, na, 8), [&](const tbb::blocked_range<int>& range) {
      sq::PosedBody body = base;
      for (int l = range.begin(); l < range.end(); ++l) {
        if (single_left[l]) {
          for (int k = 0; k < 3; ++k) body.world_from_primitive[3 + k] = arm_prims[l][k];
          for (int r = 0; r < na; ++r) {
            if (!single_right[r]) continue;
            for (int k = 3; k < 6; ++k) body.world_from_primitive[3 + k] = arm_prims[r][k];
            if (collides(body, pairs_by_kind[2][3])) f.lr_collide[l].Set(r);
          }
        }
      }
      const std::uint64_t now = done += static_cast<std::uint64_t>(range.size());
      if (progress && *progress) {
        std::lock_guard<std::mutex> lock(progress_mutex);
        (*progress)(now, total_work);
      }
    });
  }
}

std::uint64_t PoseSpace::Impl::CountPattern(const std::vector<std::uint8_t>* head_sel, const Bits* arm_sel) const {
  const Filters& f = filters;
  std::uint64_t total = 0;
  const std::size_t words = (static_cast<std::size_t>(na) + 63) / 64;
  for (int h = 0; h < nh; ++h) {
    if (head_sel && !(*head_sel)[h]) continue;
    std::vector<std::uint64_t> right(words), left(words);
    for (std::size_t w = 0; w < words; ++w) {
      right[w] = f.valid_right[h].w[w] & (arm_sel ? arm_sel->w[w] : ~std::uint64_t{0});
      left[w] = f.valid_left[h].w[w] & (arm_sel ? arm_sel->w[w] : ~std::uint64_t{0});
    }
    for (int l = 0; l < na; ++l) {
      if (!((left[l >> 6] >> (l & 63)) & 1)) continue;
      std::uint64_t n = 0;
      for (std::size_t w = 0; w < words; ++w) {
        const std::uint64_t c = f.lr_collide.empty() ? 0 : f.lr_collide[l].w[w];
        n += static_cast<std::uint64_t>(std::popcount(right[w] & ~c));
      }
      total += n;
    }
  }
  return total;
}

PoseSpace::Report PoseSpace::Count() const {
  const auto start = std::chrono::steady_clock::now();
  const Impl& m = *impl_;
  const Filters& f = m.GetFilters(nullptr, static_cast<std::uint64_t>(m.na));
  Report rep;
  rep.raw = m.raw;
  rep.arm_configs = static_cast<std::uint64_t>(m.na);
  rep.arm_configs_allowed = f.arm_rule_ok;
  for (std::size_t r = 0; r < m.options.arm_rules.size(); ++r) {
    rep.arm_configs_rejected_by_rule.emplace_back(m.options.arm_rules[r].name, f.rule_violations[r]);
  }
  const std::uint64_t pass_rules = static_cast<std::uint64_t>(m.nt) * m.nh * f.arm_rule_ok * f.arm_rule_ok;
  rep.rejected_by_rules = m.raw - pass_rules;
  rep.allowable = static_cast<std::uint64_t>(m.nt) * m.CountPattern(nullptr, nullptr);
  rep.rejected_by_collision = pass_rules - rep.allowable;
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return rep;
}

namespace {
// Allowable keys for the torso, head and arm index subsets.
std::vector<std::uint64_t> EmitKeys(const Filters& f, int nt, int nh, int na,
                                    const std::vector<std::uint8_t>* torso_sel,
                                    const std::vector<std::uint8_t>* head_sel, const Bits* arm_sel,
                                    const std::function<void(std::uint64_t, std::uint64_t)>* progress,
                                    std::uint64_t work_done, std::uint64_t total_work) {
  // The (h, l, r) pattern is the same for every torso configuration.
  std::vector<std::vector<std::uint64_t>> per_row(static_cast<std::size_t>(nh) * na);
  tbb::parallel_for(tbb::blocked_range<int>(0, nh * na, 16), [&](const tbb::blocked_range<int>& range) {
    for (int row = range.begin(); row < range.end(); ++row) {
      const int h = row / na, l = row % na;
      if (head_sel && !(*head_sel)[h]) continue;
      if (!f.valid_left[h].Get(l) || (arm_sel && !arm_sel->Get(l))) continue;
      std::vector<std::uint64_t>& out = per_row[row];
      for (int r = 0; r < na; ++r) {
        if (!f.valid_right[h].Get(r) || (arm_sel && !arm_sel->Get(r))) continue;
        if (!f.lr_collide.empty() && f.lr_collide[l].Get(r)) continue;
        out.push_back((static_cast<std::uint64_t>(h) * na + l) * na + r);
      }
    }
  });
  std::vector<std::uint64_t> pattern;
  for (const auto& row : per_row) pattern.insert(pattern.end(), row.begin(), row.end());
  const std::uint64_t block = static_cast<std::uint64_t>(nh) * na * na;
  std::size_t kept_t = 0;
  for (int t = 0; t < nt; ++t) kept_t += !torso_sel || (*torso_sel)[t];
  if (static_cast<long double>(kept_t) * pattern.size() > 2147483648.0L) {
    throw std::runtime_error("PoseSpace::EnumerateAllowable: more than 2^31 allowable poses (" +
                             std::to_string(kept_t * pattern.size()) + "); use Count()");
  }
  std::vector<std::uint64_t> keys;
  keys.reserve(kept_t * pattern.size());
  for (int t = 0; t < nt; ++t) {
    if (torso_sel && !(*torso_sel)[t]) continue;
    const std::uint64_t base = static_cast<std::uint64_t>(t) * block;
    for (std::uint64_t p : pattern) keys.push_back(base + p);
    if (progress && *progress) (*progress)(work_done + static_cast<std::uint64_t>(t) + 1, total_work);
  }
  return keys;
}
}  // namespace

std::vector<std::uint64_t> PoseSpace::EnumerateAllowable(
    Report* report, const std::function<void(std::uint64_t, std::uint64_t)>& progress) const {
  const Impl& m = *impl_;
  const std::uint64_t total_work = static_cast<std::uint64_t>(m.na) + static_cast<std::uint64_t>(m.nt);
  const std::function<void(std::uint64_t, std::uint64_t)>* p = progress ? &progress : nullptr;
  const auto start = std::chrono::steady_clock::now();
  const Filters& f = m.GetFilters(p, total_work);
  const long double allowable = static_cast<long double>(m.nt) * m.CountPattern(nullptr, nullptr);
  if (allowable > 2147483648.0L) {
    throw std::runtime_error("PoseSpace::EnumerateAllowable: " + std::to_string(static_cast<std::uint64_t>(allowable)) +
                             " allowable poses (more than 2^31) in preset \"" + m.options.preset +
                             "\"; use Count() or a coarser grid");
  }
  std::vector<std::uint64_t> keys = EmitKeys(f, m.nt, m.nh, m.na, nullptr, nullptr, nullptr, p,
                                             static_cast<std::uint64_t>(m.na), total_work);
  if (report) {
    *report = Count();
    report->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return keys;
}

std::vector<std::uint64_t> PoseSpace::CoarseAllowable(std::uint64_t target) const {
  const Impl& m = *impl_;
  const Filters& f = m.GetFilters(nullptr, static_cast<std::uint64_t>(m.na));
  // Per grid group (kGridNames): stride k and the selected indices.
  std::array<int, 9> k{};
  k.fill(1);
  const auto grids = GridsOf(m.options);
  auto selected = [&](int g, int kg) {
    const int n = grids[g]->values;
    const int count = (n - 1) / kg + 1;
    // Centre the subset in the range, except for the circular psi_t grid.
    const int offset = g == 2 ? 0 : ((n - 1) - (count - 1) * kg) / 2;
    std::vector<std::uint8_t> sel(n, 0);
    for (int j = 0; j < count; ++j) sel[offset + j * kg] = 1;
    return sel;
  };
  struct Selection {
    std::vector<std::uint8_t> torso, head;
    Bits arms;
    std::uint64_t count = 0;
  };
  auto make = [&](const std::array<int, 9>& ks) {
    std::array<std::vector<std::uint8_t>, 9> sel;
    for (int g = 0; g < 9; ++g) sel[g] = selected(g, ks[g]);
    Selection s;
    s.torso.assign(m.nt, 0);
    for (int t = 0; t < m.nt; ++t) {
      const int i0 = t / (grids[1]->values * grids[2]->values);
      const int i1 = (t / grids[2]->values) % grids[1]->values, i2 = t % grids[2]->values;
      s.torso[t] = sel[0][i0] && sel[1][i1] && sel[2][i2];
    }
    s.head.assign(m.nh, 0);
    for (int h = 0; h < m.nh; ++h) s.head[h] = sel[3][h / grids[4]->values] && sel[4][h % grids[4]->values];
    s.arms = Bits(m.na);
    for (int a = 0; a < m.na; ++a) {
      const auto d = m.ArmDigits(a);
      if (sel[5][d[0]] && sel[6][d[1]] && sel[7][d[2]] && sel[8][d[3]]) s.arms.Set(a);
    }
    std::uint64_t nt_sel = 0;
    for (auto v : s.torso) nt_sel += v;
    s.count = nt_sel * m.CountPattern(&s.head, &s.arms);
    return s;
  };
  // Tie order when several grids have equally many values left: thin the
  // angles that change the silhouette least first, the heading last.
  constexpr int kTieOrder[9] = {3, 4, 0, 1, 8, 7, 6, 5, 2};
  Selection cur = make(k);
  while (cur.count > target) {
    int best_g = -1, best_n = 1;
    for (int g : kTieOrder) {
      const int n = (grids[g]->values - 1) / k[g] + 1;
      if (n > best_n) {
        best_n = n;
        best_g = g;
      }
    }
    if (best_g < 0) break;  // a single grid point left
    std::array<int, 9> next = k;
    while ((grids[best_g]->values - 1) / next[best_g] + 1 == best_n) ++next[best_g];
    Selection s = make(next);
    if (s.count < target && s.count > 0 &&
        std::abs(std::log(static_cast<double>(s.count) / static_cast<double>(target))) >
            std::abs(std::log(static_cast<double>(cur.count) / static_cast<double>(target)))) {
      break;  // the coarser grid is further from the target than the current one
    }
    k = next;
    cur = std::move(s);
    if (cur.count == 0) break;
  }
  return EmitKeys(f, m.nt, m.nh, m.na, &cur.torso, &cur.head, &cur.arms, nullptr, 0, 0);
}

}  // namespace mvpose::exemplar
