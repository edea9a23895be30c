#include "mvpose/tracking/transition_model.h"

#include <algorithm>
#include <cassert>
#include <cstdio>
#include <cstdlib>
#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "mvpose/tracking/bvh.h"
#include "mvpose/tracking/retarget.h"

namespace mvpose::tracking {
namespace {

constexpr int kTorso = static_cast<int>(sq::Location::kTorsoCentre);
constexpr int kLeftShoulder = static_cast<int>(sq::Location::kLeftShoulder);
constexpr int kLeftElbow = static_cast<int>(sq::Location::kLeftElbow);
constexpr int kLeftWrist = static_cast<int>(sq::Location::kLeftWrist);
constexpr int kRightShoulder = static_cast<int>(sq::Location::kRightShoulder);
constexpr int kRightElbow = static_cast<int>(sq::Location::kRightElbow);
constexpr int kRightWrist = static_cast<int>(sq::Location::kRightWrist);

double Cm(const Eigen::Vector3d& a, const Eigen::Vector3d& b) { return 100.0 * (a - b).norm(); }

// Linear-interpolated quantile of sorted values.
double Quantile(const std::vector<double>& sorted, double q) {
  const double x = q * static_cast<double>(sorted.size() - 1);
  const auto i = static_cast<std::size_t>(std::floor(x));
  const std::size_t j = std::min(i + 1, sorted.size() - 1);
  const double f = x - static_cast<double>(i);
  return (1 - f) * sorted[i] + f * sorted[j];
}

// Normalised histogram (per unit) of `values` on [0, n * width), Gaussian
// smoothed with `sigma` (same unit; 0 = none), mirrored at 0 and, with
// mirror_high, at the upper end (both ends of a bounded variable).
std::vector<double> SmoothedHistogram(const std::vector<double>& values, int n, double width, double sigma,
                                      bool mirror_high) {
  std::vector<double> hist(n, 0.0);
  for (double v : values) {
    int b = static_cast<int>(std::floor(v / width));
    if (mirror_high && b == n) b = n - 1;  // the upper end itself
    if (b >= 0 && b < n) hist[b] += 1.0;
  }
  const double total = std::max<double>(1.0, static_cast<double>(values.size()));
  for (double& h : hist) h /= total * width;
  if (!(sigma > 0)) return hist;
  const double sb = sigma / width;  // in bins
  const int r = static_cast<int>(std::ceil(3 * sb));
  std::vector<double> w(2 * r + 1);
  double wsum = 0;
  for (int k = -r; k <= r; ++k) wsum += (w[k + r] = std::exp(-0.5 * k * k / (sb * sb)));
  for (double& x : w) x /= wsum;
  std::vector<double> smooth(n, 0.0);
  for (int b = 0; b < n; ++b) {
    for (int k = -r; k <= r; ++k) {
      int src = b + k;
      if (src < 0) src = -src - 1;  // mirror about 0
      if (src >= n) {
        if (!mirror_high) continue;
        src = 2 * n - 1 - src;
        if (src < 0) continue;
      }
      smooth[b] += w[k + r] * hist[src];
    }
  }
  return smooth;
}

// Histogram density (per cm) of `values` on [0, max), Gaussian-smoothed
// (mirrored at 0, where the magnitudes stop), mixed with the uniform floor.
// Returns the histogram part before mixing in *raw (what the JSON stores).
DisplacementDensity MakeDensity(const std::vector<double>& values, const TransitionTrainingOptions& o,
                                std::vector<double>* raw) {
  const int n = static_cast<int>(std::lround(o.max_cm / o.bin_width_cm));
  *raw = SmoothedHistogram(values, n, o.bin_width_cm, o.smoothing_sigma_cm, /*mirror_high=*/false);
  DisplacementDensity d;
  d.bin_width_cm = o.bin_width_cm;
  d.floor = o.floor_weight / o.max_cm;
  d.samples = static_cast<long long>(values.size());
  d.density.resize(n);
  for (int b = 0; b < n; ++b) d.density[b] = (1 - o.floor_weight) * (*raw)[b] + d.floor;
  d.UpdateLog();
  return d;
}

int HeadingBins(double bin_deg) { return std::max(1, static_cast<int>(std::lround(180.0 / bin_deg))); }

double RoundSignificant(double v, int digits) {
  if (v == 0 || !std::isfinite(v)) return v;
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return std::strtod(buf, nullptr);
}

// Puts arrays of numbers on one line (the indented dump gives one line per
// number, which makes the file several times longer).
std::string CompactNumberArrays(const std::string& in) {
  std::string out;
  out.reserve(in.size());
  auto numeric = [](char c) { return (c >= '0' && c <= '9') || c == '-'; };
  for (std::size_t i = 0; i < in.size(); ++i) {
    if (in[i] == '\n') {
      std::size_t k = i + 1;
      while (k < in.size() && in[k] == ' ') ++k;
      const char prev = out.empty() ? '\0' : out.back();
      const char next = k < in.size() ? in[k] : '\0';
      const bool prev_ok = prev == '[' || prev == ',' || numeric(prev);
      const bool next_ok = numeric(next) || (next == ']' && numeric(prev));
      if (prev_ok && next_ok && !(prev == ',' && !numeric(next))) {
        if (prev == ',') out.push_back(' ');
        i = k - 1;
        continue;
      }
    }
    out.push_back(in[i]);
  }
  return out;
}

}  // namespace

namespace {
std::vector<double> Logs(const std::vector<double>& v) {
  std::vector<double> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = std::log(v[i]);
  return out;
}

// Linear interpolation between bin centres; x in units of bins relative to
// the first centre, held constant beyond the first and last centres.
double InterpolateCentres(const std::vector<double>& v, double x) {
  const int n = static_cast<int>(v.size());
  if (x <= 0) return v[0];
  const int i = static_cast<int>(x);
  if (i >= n - 1) return v[n - 1];
  const double f = x - i;
  return (1 - f) * v[i] + f * v[i + 1];
}
}  // namespace

void DisplacementDensity::UpdateLog() { log_density = Logs(density); }

double DisplacementDensity::LogDensity(double d_cm) const {
  assert(log_density.size() == density.size() && !density.empty());
  const int n = static_cast<int>(log_density.size());
  const double x = d_cm / bin_width_cm - 0.5;  // in units of bins, relative to the first centre
  if (!(x < n - 0.5)) return std::log(floor);  // beyond the support (or NaN)
  return InterpolateCentres(log_density, x);
}

void HeadingDensity::UpdateLog() { log_density = Logs(density); }

double HeadingDensity::LogDensity(double alpha) const {
  assert(log_density.size() == density.size() && !density.empty());
  const int n = static_cast<int>(log_density.size());
  if (!std::isfinite(alpha)) return log_density[n / 2];
  return InterpolateCentres(log_density, std::clamp(alpha, 0.0, std::numbers::pi) / bin_width_rad - 0.5);
}

bool TransitionTrainingOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(fps > 0)) return fail("fps must be > 0");
  if (!(bin_width_cm > 0)) return fail("bin_width_cm must be > 0");
  if (!(max_cm > bin_width_cm)) return fail("max_cm must exceed bin_width_cm");
  if (max_cm / bin_width_cm > 100000) return fail("too many bins (max_cm / bin_width_cm > 1e5)");
  if (!(smoothing_sigma_cm >= 0)) return fail("smoothing_sigma_cm must be >= 0");
  if (!(floor_weight > 0 && floor_weight < 1)) return fail("floor_weight must be in (0, 1)");
  if (heading) {
    for (int i = 0; i < kNumHeadingBins - 1; ++i)
      if (!(std::isfinite(heading_speed_limits_cm[i]) && heading_speed_limits_cm[i] > 0) ||
          (i > 0 && !(heading_speed_limits_cm[i] > heading_speed_limits_cm[i - 1])))
        return fail("heading_speed_limits_cm must be finite, > 0 and increasing");
    if (!(heading_bin_deg > 0 && heading_bin_deg <= 90)) return fail("heading_bin_deg must be in (0, 90]");
    if (!(heading_smoothing_deg >= 0 && heading_smoothing_deg <= 90))
      return fail("heading_smoothing_deg must be in [0, 90]");
    if (!(heading_floor_weight > 0 && heading_floor_weight < 1)) return fail("heading_floor_weight must be in (0, 1)");
    if (!(heading_position_noise_cm >= 0 && std::isfinite(heading_position_noise_cm)))
      return fail("heading_position_noise_cm must be finite and >= 0");
  }
  return true;
}

int TransitionModel::BinOf(double d_cm, const std::array<double, kNumConditionBins - 1>& limits) {
  int b = 0;
  while (b < kNumConditionBins - 1 && d_cm >= limits[b]) ++b;
  return b;
}

double TransitionModel::LogTransitionFromDisplacements(double torso, double left_shoulder,
                                                       double left_elbow, double left_wrist,
                                                       double right_shoulder, double right_elbow,
                                                       double right_wrist) const {
  if (empty()) throw std::runtime_error("TransitionModel: the model is empty (not trained or loaded)");
  double l = densities_[kTorso].LogDensity(torso);
  auto arm = [&](double sh, double elb, double wr) {
    return densities_[kShoulder].LogDensity(sh) +
           densities_[kElbowGivenShoulder + BinOf(sh, shoulder_limits_cm_)].LogDensity(elb) +
           densities_[kWristGivenElbow + BinOf(elb, elbow_limits_cm_)].LogDensity(wr);
  };
  l += arm(left_shoulder, left_elbow, left_wrist);
  l += arm(right_shoulder, right_elbow, right_wrist);
  return l;
}

double TransitionModel::LogTransition(const LocationArray& a, const LocationArray& b) const {
  return LogTransitionFromDisplacements(Cm(a[kTorso], b[kTorso]), Cm(a[kLeftShoulder], b[kLeftShoulder]),
                                        Cm(a[kLeftElbow], b[kLeftElbow]), Cm(a[kLeftWrist], b[kLeftWrist]),
                                        Cm(a[kRightShoulder], b[kRightShoulder]),
                                        Cm(a[kRightElbow], b[kRightElbow]), Cm(a[kRightWrist], b[kRightWrist]));
}

namespace {
// The angle between a horizontal displacement d and the front of a
// shoulder line s (left minus right), in [0, pi]; pi / 2 if either is 0.
double AngleToFront(const Eigen::Vector2d& d, const Eigen::Vector2d& s) {
  // The front of the body: the shoulder line (left minus right) turned by
  // -90 degrees about the up axis.
  const Eigen::Vector2d facing(s.y(), -s.x());
  const double dn = d.norm(), fn = facing.norm();
  if (!(dn > 1e-9) || !(fn > 1e-9)) return 0.5 * std::numbers::pi;
  return std::atan2(std::abs(d.x() * facing.y() - d.y() * facing.x()), d.dot(facing));
}
}  // namespace

double TransitionModel::HeadingAngle(const LocationArray& a, const LocationArray& b, double* speed_cm) {
  const Eigen::Vector2d d = (b[kTorso] - a[kTorso]).head<2>();
  const Eigen::Vector2d s = (a[kLeftShoulder] - a[kRightShoulder] + b[kLeftShoulder] - b[kRightShoulder]).head<2>();
  if (speed_cm) *speed_cm = 100.0 * d.norm();
  return AngleToFront(d, s);
}

double TransitionModel::FacingAngle(const LocationArray& l, const Eigen::Vector3d& motion) {
  return AngleToFront(motion.head<2>(), (l[kLeftShoulder] - l[kRightShoulder]).head<2>());
}

double TransitionModel::LogHeading(const LocationArray& a, const LocationArray& b) const {
  if (!has_heading()) return 0.0;
  double speed = 0;
  const double alpha = HeadingAngle(a, b, &speed);
  return LogHeading(alpha, speed);
}

double TransitionModel::LogHeading(double alpha, double speed_cm) const {
  if (!has_heading()) return 0.0;
  int bin = 0;
  while (bin < kNumHeadingBins - 1 && speed_cm >= heading_limits_cm_[bin]) ++bin;
  return heading_[bin].LogDensity(alpha);
}

Eigen::MatrixXf TransitionModel::LogTransitionMatrix(std::span<const LocationArray> prev,
                                                     std::span<const LocationArray> next,
                                                     double weight, double heading_weight) const {
  if (empty()) throw std::runtime_error("TransitionModel: the model is empty (not trained or loaded)");
  Eigen::MatrixXf m(static_cast<Eigen::Index>(prev.size()), static_cast<Eigen::Index>(next.size()));
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, prev.size(), 16),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t i = r.begin(); i < r.end(); ++i)
                        for (std::size_t j = 0; j < next.size(); ++j)
                          m(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = static_cast<float>(
                              weight * (LogTransition(prev[i], next[j]) +
                                        (heading_weight > 0 ? heading_weight * LogHeading(prev[i], next[j]) : 0.0)));
                    });
  return m;
}

// ---------------------------------------------------------------------------
// JSON

namespace {
const char* kDensityNames[TransitionModel::kNumDensities] = {
    "torso",
    "shoulder",
    "elbow_given_shoulder_bin0",
    "elbow_given_shoulder_bin1",
    "elbow_given_shoulder_bin2",
    "elbow_given_shoulder_bin3",
    "wrist_given_elbow_bin0",
    "wrist_given_elbow_bin1",
    "wrist_given_elbow_bin2",
    "wrist_given_elbow_bin3",
};
}  // namespace

std::string TransitionModel::ToJson() const {
  using nlohmann::ordered_json;
  ordered_json j;
  j["format"] = "mvpose.transition_model";
  j["version"] = 2;
  j["description"] =
      "Transition likelihood of method/tracking.md (T4): densities (per cm) of the 3D displacement "
      "magnitude per frame of the torso centre, shoulders, elbows given the shoulder bin and wrists "
      "given the elbow bin; left and right pooled. density = (1 - floor_weight) * histogram + "
      "floor_weight / max_cm; beyond max_cm: floor_weight / max_cm.";
  j["fps"] = fps_;
  j["units"] = "cm per frame";
  j["bin_width_cm"] = options_.bin_width_cm;
  j["max_cm"] = options_.max_cm;
  j["smoothing_sigma_cm"] = options_.smoothing_sigma_cm;
  j["floor_weight"] = options_.floor_weight;
  j["shoulder_limits_cm"] = {RoundSignificant(shoulder_limits_cm_[0], 6), RoundSignificant(shoulder_limits_cm_[1], 6),
                             RoundSignificant(shoulder_limits_cm_[2], 6)};
  j["elbow_limits_cm"] = {RoundSignificant(elbow_limits_cm_[0], 6), RoundSignificant(elbow_limits_cm_[1], 6),
                          RoundSignificant(elbow_limits_cm_[2], 6)};
  ordered_json prov;
  prov["method"] = provenance_.method;
  prov["total_frames"] = provenance_.total_frames;
  prov["displacement_pairs"] = provenance_.displacement_pairs;
  ordered_json sources = ordered_json::array();
  for (const auto& s : provenance_.sources) sources.push_back({{"name", s.name}, {"frames", s.frames}});
  prov["sources"] = sources;
  j["provenance"] = prov;
  ordered_json dens;
  for (int d = 0; d < kNumDensities; ++d) {
    const DisplacementDensity& dd = densities_[d];
    ordered_json h = ordered_json::array();
    // The histogram part (before the floor), 3 significant digits.
    for (double v : dd.density) {
      const double hist = (v - dd.floor) / (1 - options_.floor_weight);
      h.push_back(hist <= 1e-12 ? 0.0 : RoundSignificant(hist, 3));
    }
    while (!h.empty() && h.back() == 0.0) h.erase(h.size() - 1);
    dens[kDensityNames[d]]["samples"] = dd.samples;
    dens[kDensityNames[d]]["histogram"] = h;
  }
  j["densities"] = dens;
  if (has_heading()) {
    ordered_json hj;
    hj["description"] =
        "Walking-direction term: density (per radian) of the angle between the horizontal torso-centre "
        "displacement and the facing direction (the horizontal normal of the shoulder line), per bin of the "
        "horizontal torso speed (cm per frame); learned with Gaussian noise of position_noise_cm on each "
        "frame's torso position. density = (1 - floor_weight) * histogram + floor_weight / pi.";
    hj["speed_limits_cm"] = {heading_limits_cm_[0], heading_limits_cm_[1], heading_limits_cm_[2]};
    hj["bin_width_deg"] = options_.heading_bin_deg;
    hj["smoothing_deg"] = options_.heading_smoothing_deg;
    hj["floor_weight"] = options_.heading_floor_weight;
    hj["position_noise_cm"] = options_.heading_position_noise_cm;
    ordered_json bins = ordered_json::array();
    const double floor = options_.heading_floor_weight / std::numbers::pi;
    for (const HeadingDensity& hd : heading_) {
      ordered_json h = ordered_json::array();
      for (double v : hd.density) {
        const double hist = (v - floor) / (1 - options_.heading_floor_weight);
        h.push_back(hist <= 1e-12 ? 0.0 : RoundSignificant(hist, 3));
      }
      bins.push_back({{"samples", hd.samples}, {"histogram", h}});
    }
    hj["densities"] = bins;
    j["heading"] = hj;
  }
  return CompactNumberArrays(j.dump(1)) + "\n";
}

TransitionModel TransitionModel::FromJson(std::string_view json_text, std::string_view source) {
  const std::string src(source);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(src + ": not valid JSON: " + e.what());
  }
  auto need = [&](const nlohmann::json& o, const char* key) -> const nlohmann::json& {
    if (!o.is_object() || !o.contains(key)) throw std::runtime_error(src + ": missing key '" + key + "'");
    return o.at(key);
  };
  auto number = [&](const nlohmann::json& o, const char* key) {
    const auto& v = need(o, key);
    if (!v.is_number()) throw std::runtime_error(src + ": '" + key + "' must be a number");
    return v.get<double>();
  };
  if (!j.is_object() || j.value("format", "") != "mvpose.transition_model")
    throw std::runtime_error(src + ": expected \"format\": \"mvpose.transition_model\"");
  const int version = j.contains("version") && j["version"].is_number_integer() ? j["version"].get<int>() : 0;
  if (version != 1 && version != 2) throw std::runtime_error(src + ": unsupported version (expected 1 or 2)");
  TransitionModel m;
  m.fps_ = number(j, "fps");
  m.options_.fps = m.fps_;
  m.options_.bin_width_cm = number(j, "bin_width_cm");
  m.options_.max_cm = number(j, "max_cm");
  m.options_.smoothing_sigma_cm = number(j, "smoothing_sigma_cm");
  m.options_.floor_weight = number(j, "floor_weight");
  std::string why;
  if (!m.options_.IsValid(&why)) throw std::runtime_error(src + ": " + why);
  auto limits = [&](const char* key, std::array<double, kNumConditionBins - 1>* out) {
    const auto& v = need(j, key);
    if (!v.is_array() || v.size() != kNumConditionBins - 1)
      throw std::runtime_error(src + ": '" + key + "' must be an array of 3 numbers");
    for (int i = 0; i < kNumConditionBins - 1; ++i) {
      if (!v[i].is_number()) throw std::runtime_error(src + ": '" + key + "' must hold numbers");
      (*out)[i] = v[i].get<double>();
      if (!(std::isfinite((*out)[i]) && (*out)[i] >= 0) || (i > 0 && (*out)[i] < (*out)[i - 1]))
        throw std::runtime_error(src + ": '" + key + "' must be finite, >= 0 and increasing");
    }
  };
  limits("shoulder_limits_cm", &m.shoulder_limits_cm_);
  limits("elbow_limits_cm", &m.elbow_limits_cm_);
  if (j.contains("provenance")) {
    const auto& p = j["provenance"];
    m.provenance_.method = p.value("method", "");
    m.provenance_.total_frames = p.value("total_frames", 0LL);
    m.provenance_.displacement_pairs = p.value("displacement_pairs", 0LL);
    if (p.contains("sources") && p["sources"].is_array())
      for (const auto& s : p["sources"]) m.provenance_.sources.push_back({s.value("name", ""), s.value("frames", 0)});
  }
  const auto& dens = need(j, "densities");
  const int n = static_cast<int>(std::lround(m.options_.max_cm / m.options_.bin_width_cm));
  for (int d = 0; d < kNumDensities; ++d) {
    const auto& dj = need(dens, kDensityNames[d]);
    const auto& h = need(dj, "histogram");
    if (!h.is_array() || static_cast<int>(h.size()) > n)
      throw std::runtime_error(src + ": densities." + kDensityNames[d] + ".histogram must be an array of at most " +
                               std::to_string(n) + " numbers");
    DisplacementDensity& dd = m.densities_[d];
    dd.bin_width_cm = m.options_.bin_width_cm;
    dd.floor = m.options_.floor_weight / m.options_.max_cm;
    dd.samples = dj.value("samples", 0LL);
    dd.density.assign(n, dd.floor);
    for (std::size_t b = 0; b < h.size(); ++b) {
      if (!h[b].is_number() || !(h[b].get<double>() >= 0) || !std::isfinite(h[b].get<double>()))
        throw std::runtime_error(src + ": densities." + kDensityNames[d] + ".histogram[" + std::to_string(b) +
                                 "] must be a finite number >= 0");
      dd.density[b] += (1 - m.options_.floor_weight) * h[b].get<double>();
    }
    dd.UpdateLog();
  }
  m.options_.heading = version >= 2 && j.contains("heading");
  if (m.options_.heading) {
    const auto& hj = j["heading"];
    m.options_.heading_bin_deg = number(hj, "bin_width_deg");
    m.options_.heading_smoothing_deg = number(hj, "smoothing_deg");
    m.options_.heading_floor_weight = number(hj, "floor_weight");
    m.options_.heading_position_noise_cm = number(hj, "position_noise_cm");
    const auto& lim = need(hj, "speed_limits_cm");
    if (!lim.is_array() || lim.size() != kNumHeadingBins - 1)
      throw std::runtime_error(src + ": 'heading.speed_limits_cm' must be an array of 3 numbers");
    for (int i = 0; i < kNumHeadingBins - 1; ++i) {
      if (!lim[i].is_number()) throw std::runtime_error(src + ": 'heading.speed_limits_cm' must hold numbers");
      m.options_.heading_speed_limits_cm[i] = m.heading_limits_cm_[i] = lim[i].get<double>();
    }
    if (!m.options_.IsValid(&why)) throw std::runtime_error(src + ": heading: " + why);
    const auto& bins = need(hj, "densities");
    if (!bins.is_array() || bins.size() != kNumHeadingBins)
      throw std::runtime_error(src + ": 'heading.densities' must be an array of " + std::to_string(kNumHeadingBins) +
                               " densities");
    const int nh = HeadingBins(m.options_.heading_bin_deg);
    const double floor = m.options_.heading_floor_weight / std::numbers::pi;
    for (int b = 0; b < kNumHeadingBins; ++b) {
      const std::string where = src + ": heading.densities[" + std::to_string(b) + "]";
      const auto& h = need(bins[b], "histogram");
      if (!h.is_array() || static_cast<int>(h.size()) != nh)
        throw std::runtime_error(where + ".histogram must be an array of " + std::to_string(nh) + " numbers");
      HeadingDensity& hd = m.heading_[b];
      hd.bin_width_rad = std::numbers::pi / nh;
      hd.samples = bins[b].value("samples", 0LL);
      hd.density.assign(nh, floor);
      for (int k = 0; k < nh; ++k) {
        if (!h[k].is_number() || !std::isfinite(h[k].get<double>()) || !(h[k].get<double>() >= 0))
          throw std::runtime_error(where + ".histogram[" + std::to_string(k) + "] must be a finite number >= 0");
        hd.density[k] += (1 - m.options_.heading_floor_weight) * h[k].get<double>();
      }
      hd.UpdateLog();
    }
  }
  return m;
}

TransitionModel TransitionModel::Read(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot open the transition model");
  std::ostringstream ss;
  ss << in.rdbuf();
  return FromJson(ss.str(), path.string());
}

// ---------------------------------------------------------------------------
// Training

TransitionModelTrainer::TransitionModelTrainer(const TransitionTrainingOptions& options)
    : options_(options), noise_rng_(options.heading_noise_seed) {
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("TransitionTrainingOptions: " + why);
}

void TransitionModelTrainer::AddLocations(std::span<const LocationArray> frames, const std::string& name) {
  for (std::size_t f = 0; f < frames.size(); ++f)
    for (const auto& p : frames[f])
      if (!p.allFinite())
        throw std::invalid_argument(name + ": frame " + std::to_string(f) + " has a non-finite location");
  for (std::size_t f = 1; f < frames.size(); ++f) {
    const LocationArray& a = frames[f - 1];
    const LocationArray& b = frames[f];
    torso_.push_back(Cm(a[kTorso], b[kTorso]));
    for (const auto& [sh, el, wr] : {std::array<int, 3>{kLeftShoulder, kLeftElbow, kLeftWrist},
                                     std::array<int, 3>{kRightShoulder, kRightElbow, kRightWrist}}) {
      shoulder_.push_back(Cm(a[sh], b[sh]));
      elbow_.push_back(Cm(a[el], b[el]));
      wrist_.push_back(Cm(a[wr], b[wr]));
    }
  }
  if (options_.heading && frames.size() >= 2) {
    // Each frame's torso position jitters as a recovered pose would.
    std::normal_distribution<double> noise(0.0, 0.01 * options_.heading_position_noise_cm);
    std::vector<LocationArray> noisy(frames.begin(), frames.end());
    for (LocationArray& l : noisy) {
      l[kTorso].x() += noise(noise_rng_);
      l[kTorso].y() += noise(noise_rng_);
    }
    for (std::size_t f = 1; f < noisy.size(); ++f) {
      double speed = 0;
      heading_angle_.push_back(TransitionModel::HeadingAngle(noisy[f - 1], noisy[f], &speed));
      heading_speed_.push_back(speed);
    }
  }
  provenance_.sources.push_back({name, static_cast<int>(frames.size())});
  provenance_.total_frames += static_cast<long long>(frames.size());
  provenance_.displacement_pairs += frames.empty() ? 0 : static_cast<long long>(frames.size() - 1);
}

void TransitionModelTrainer::AddSequence(const MotionSequence& sequence) {
  if (std::abs(sequence.fps - options_.fps) > 0.01 * options_.fps)
    throw std::invalid_argument(sequence.source + ": motion at " + std::to_string(sequence.fps) +
                                " Hz, the model is trained at " + std::to_string(options_.fps) + " Hz");
  std::vector<LocationArray> frames;
  frames.reserve(sequence.frames.size());
  for (const MotionFrame& f : sequence.frames) frames.push_back(f.locations);
  AddLocations(frames, sequence.source);
}

TransitionModel TransitionModelTrainer::Build() const {
  if (torso_.size() < 4)
    throw std::runtime_error("TransitionModelTrainer: need at least 4 consecutive frame pairs, got " +
                             std::to_string(torso_.size()));
  TransitionModel m;
  m.fps_ = options_.fps;
  m.options_ = options_;
  m.provenance_ = provenance_;
  m.provenance_.method = method_;
  std::vector<double> s = shoulder_, e = elbow_;
  std::sort(s.begin(), s.end());
  std::sort(e.begin(), e.end());
  for (int q = 0; q < kNumConditionBins - 1; ++q) {
    // Rounded as stored, so that a model and its JSON bin alike.
    m.shoulder_limits_cm_[q] = RoundSignificant(Quantile(s, (q + 1.0) / kNumConditionBins), 6);
    m.elbow_limits_cm_[q] = RoundSignificant(Quantile(e, (q + 1.0) / kNumConditionBins), 6);
  }
  std::array<std::vector<double>, TransitionModel::kNumDensities> samples;
  samples[TransitionModel::kTorso] = torso_;
  samples[TransitionModel::kShoulder] = shoulder_;
  for (std::size_t k = 0; k < shoulder_.size(); ++k) {
    samples[TransitionModel::kElbowGivenShoulder + TransitionModel::BinOf(shoulder_[k], m.shoulder_limits_cm_)]
        .push_back(elbow_[k]);
    samples[TransitionModel::kWristGivenElbow + TransitionModel::BinOf(elbow_[k], m.elbow_limits_cm_)].push_back(
        wrist_[k]);
  }
  for (int d = 0; d < TransitionModel::kNumDensities; ++d) {
    std::vector<double> raw;
    m.densities_[d] = MakeDensity(samples[d], options_, &raw);
    // Store-and-load consistency: the density as the JSON will hold it.
    for (std::size_t b = 0; b < raw.size(); ++b) {
      const double h = raw[b] <= 1e-12 ? 0.0 : RoundSignificant(raw[b], 3);
      m.densities_[d].density[b] = (1 - options_.floor_weight) * h + m.densities_[d].floor;
    }
    m.densities_[d].UpdateLog();
  }
  if (options_.heading) {
    m.heading_limits_cm_ = options_.heading_speed_limits_cm;
    std::array<std::vector<double>, kNumHeadingBins> by_speed;
    for (std::size_t k = 0; k < heading_angle_.size(); ++k) {
      int bin = 0;
      while (bin < kNumHeadingBins - 1 && heading_speed_[k] >= m.heading_limits_cm_[bin]) ++bin;
      by_speed[bin].push_back(heading_angle_[k]);
    }
    const int n = HeadingBins(options_.heading_bin_deg);
    const double width = std::numbers::pi / n;
    const double floor = options_.heading_floor_weight / std::numbers::pi;
    for (int b = 0; b < kNumHeadingBins; ++b) {
      const std::vector<double> raw = SmoothedHistogram(by_speed[b], n, width,
                                                        options_.heading_smoothing_deg * std::numbers::pi / 180.0,
                                                        /*mirror_high=*/true);
      HeadingDensity& hd = m.heading_[b];
      hd.bin_width_rad = width;
      hd.samples = static_cast<long long>(by_speed[b].size());
      hd.density.resize(n);
      // An empty bin is uniform; values rounded as the JSON stores them.
      for (int k = 0; k < n; ++k) {
        const double h = by_speed[b].empty() ? RoundSignificant(1.0 / std::numbers::pi, 3) : (raw[k] <= 1e-12 ? 0.0 : RoundSignificant(raw[k], 3));
        hd.density[k] = (1 - options_.heading_floor_weight) * h + floor;
      }
      hd.UpdateLog();
    }
  }
  return m;
}

TransitionModel TrainTransitionModelFromBvh(
    std::span<const std::filesystem::path> bvh_files, const TransitionTrainingOptions& options,
    const std::function<void(int, int, const std::filesystem::path&)>& progress) {
  TransitionModelTrainer trainer(options);
  trainer.set_method(
      "BVH retargeted to the generic body model (mvpose::tracking::Retarget, fit_pose = false; the "
      "subject's locations from its part frames), resampled to fps");
  const sq::BodyShape shape = sq::BodyShape::Generic();
  RetargetOptions ro;
  ro.fps = options.fps;
  ro.fit_pose = false;
  const int n = static_cast<int>(bvh_files.size());
  for (int i = 0; i < n; ++i) {
    const std::filesystem::path& path = bvh_files[i];
    if (progress) progress(i, n, path);
    MotionSequence seq = Retarget(ReadBvh(path), shape, ro);
    std::string name = path.filename().string();
    if (path.has_parent_path() && !path.parent_path().filename().empty())
      name = path.parent_path().filename().string() + "/" + name;
    seq.source = name;
    trainer.AddSequence(seq);
  }
  return trainer.Build();
}

// ---------------------------------------------------------------------------
// The embedded default model.

#ifdef MVPOSE_HAVE_DEFAULT_MOTION_MODEL
namespace {
#include "mvpose_default_motion_model.inc"  // kDefaultMotionModelJson (generated from resources/motion.json)
}  // namespace
#endif

const TransitionModel& DefaultTransitionModel() {
#ifdef MVPOSE_HAVE_DEFAULT_MOTION_MODEL
  static const TransitionModel model =
      TransitionModel::FromJson(kDefaultMotionModelJson, "libtracking/resources/motion.json");
  return model;
#else
  throw std::runtime_error(
      "DefaultTransitionModel: libtracking was built without resources/motion.json (train it with "
      "`mvpose motion train`)");
#endif
}

}  // namespace mvpose::tracking
