// Pose-error evaluation (protocol in evaluation.h, docs/datasets.md).
#include "mvpose/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "mvpose/dataset.h"
#include "mvpose/sq/metrics.h"

namespace mvpose {
namespace {

using json = nlohmann::ordered_json;  // output in the documented order

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kCm = 100.0;

// Pose errors of matched person-frames: d_x and the 8 location distances (m).
struct Samples {
  std::vector<double> pose;
  std::array<std::vector<double>, sq::kNumLocations> location;

  void Add(const std::array<double, sq::kNumLocations>& d) {
    double sum = 0;
    for (int l = 0; l < sq::kNumLocations; ++l) {
      location[l].push_back(d[l]);
      sum += d[l];
    }
    pose.push_back(sum / sq::kNumLocations);  // method/superquadric.md (Q10)
  }
};

// Population mean and std in cm; NaN for no samples.
void MeanStd(const std::vector<double>& v, double* mean_cm, double* std_cm) {
  if (v.empty()) {
    *mean_cm = *std_cm = kNaN;
    return;
  }
  double sum = 0;
  for (double x : v) sum += x;
  const double mean = sum / static_cast<double>(v.size());
  double ss = 0;
  for (double x : v) ss += (x - mean) * (x - mean);
  *mean_cm = mean * kCm;
  *std_cm = std::sqrt(ss / static_cast<double>(v.size())) * kCm;
}

ErrorStats Summarise(const Samples& s) {
  ErrorStats e;
  e.count = static_cast<int>(s.pose.size());
  MeanStd(s.pose, &e.mean_cm, &e.std_cm);
  for (int l = 0; l < sq::kNumLocations; ++l)
    MeanStd(s.location[l], &e.per_location_cm[l], &e.per_location_std_cm[l]);
  return e;
}

std::map<int, const FrameRecord*> ByFrame(const std::vector<FrameRecord>& records,
                                          const char* what) {
  std::map<int, const FrameRecord*> m;
  for (const FrameRecord& r : records) {
    if (!m.emplace(r.frame, &r).second) {
      throw std::invalid_argument(std::string("Evaluate: ") + what + " frame " +
                                  std::to_string(r.frame) + " occurs twice");
    }
  }
  return m;
}

json Number(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

json LocationsJson(const std::array<double, sq::kNumLocations>& v) {
  json o = json::object();
  for (int l = 0; l < sq::kNumLocations; ++l)
    o[std::string(sq::Name(static_cast<sq::Location>(l)))] = Number(v[l]);
  return o;
}

// Column order of method/results.md Table 4.2.
constexpr sq::Location kTableOrder[sq::kNumLocations] = {
    sq::Location::kTorsoCentre, sq::Location::kHeadCentre, sq::Location::kRightShoulder,
    sq::Location::kRightElbow,  sq::Location::kRightWrist, sq::Location::kLeftShoulder,
    sq::Location::kLeftElbow,   sq::Location::kLeftWrist};
constexpr const char* kTableHeader[sq::kNumLocations] = {"torso",   "head", "r.sh",  "r.elb",
                                                         "r.wrist", "l.sh", "l.elb", "l.wrist"};

std::string Fixed1(double x) {
  if (!std::isfinite(x)) return "n/a";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.1f", x);
  return buf;
}

std::string LocationRow(const std::string& label, const std::array<double, sq::kNumLocations>& mean,
                        const std::array<double, sq::kNumLocations>& std_dev) {
  std::string row = "| " + label + " |";
  for (sq::Location l : kTableOrder) {
    const int i = static_cast<int>(l);
    row += " " + Fixed1(mean[i]) + "/" + Fixed1(std_dev[i]) + " |";
  }
  return row + "\n";
}

}  // namespace

bool EvaluationOptions::IsValid(std::string* why) const {
  if (!(std::isfinite(match_radius_m) && match_radius_m > 0)) {
    if (why != nullptr) *why = "match_radius_m must be a finite number > 0";
    return false;
  }
  if (!(std::isfinite(correct_threshold_m) && correct_threshold_m > 0)) {
    if (why != nullptr) *why = "correct_threshold_m must be a finite number > 0";
    return false;
  }
  return true;
}

double ShoulderHeading(const PersonRecord& person) {
  const Eigen::Vector3d line =
      person.LocationOf(sq::Location::kRightShoulder) - person.LocationOf(sq::Location::kLeftShoulder);
  return std::atan2(line.y(), line.x());
}

EvaluationResult Evaluate(const std::vector<FrameRecord>& estimates,
                          const std::vector<FrameRecord>& ground_truth,
                          const EvaluationOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("Evaluate: " + why);
  const auto gt_frames = ByFrame(ground_truth, "ground-truth");
  const auto est_frames = ByFrame(estimates, "estimate");

  EvaluationResult result;
  result.correct_threshold_cm = options.correct_threshold_m * kCm;
  Samples all;
  std::map<int, Samples> per_person;
  std::map<int, PersonEvaluation> persons;
  int correct = 0, turned = 0;

  for (const auto& [frame, gt] : gt_frames) {
    ++result.frames;
    const auto it = est_frames.find(frame);
    const std::vector<PersonRecord> no_estimates;
    const std::vector<PersonRecord>& est =
        it == est_frames.end() ? no_estimates : it->second->people;
    const std::vector<PersonRecord>& truth = gt->people;

    // Greedy one-to-one matching by torso distance, ascending; ties keep
    // the input order (stable sort), so results do not depend on chance.
    struct Pair {
      double distance;
      size_t g, e;
    };
    std::vector<Pair> pairs;
    for (size_t g = 0; g < truth.size(); ++g) {
      for (size_t e = 0; e < est.size(); ++e) {
        const double d = (truth[g].LocationOf(sq::Location::kTorsoCentre) -
                          est[e].LocationOf(sq::Location::kTorsoCentre))
                             .norm();
        if (d <= options.match_radius_m) pairs.push_back({d, g, e});
      }
    }
    std::stable_sort(pairs.begin(), pairs.end(),
                     [](const Pair& a, const Pair& b) { return a.distance < b.distance; });
    std::vector<int> match_of_gt(truth.size(), -1);
    std::vector<bool> est_used(est.size(), false);
    for (const Pair& p : pairs) {
      if (match_of_gt[p.g] >= 0 || est_used[p.e]) continue;
      match_of_gt[p.g] = static_cast<int>(p.e);
      est_used[p.e] = true;
    }

    FrameEvaluation fe;
    fe.frame = frame;
    fe.people = static_cast<int>(truth.size());
    double frame_sum = 0;
    for (size_t g = 0; g < truth.size(); ++g) {
      PersonEvaluation& pe = persons[truth[g].id];
      pe.id = truth[g].id;
      ++pe.frames;
      if (match_of_gt[g] < 0) {
        ++pe.missing;
        ++result.missing;
        continue;
      }
      const PersonRecord& e = est[match_of_gt[g]];
      const std::array<double, sq::kNumLocations> d = sq::LocationDistances(e.locations, truth[g].locations);
      all.Add(d);
      per_person[truth[g].id].Add(d);
      const double dx = all.pose.back();
      if (dx < options.correct_threshold_m) ++correct;
      const double offset = std::remainder(ShoulderHeading(e) - ShoulderHeading(truth[g]), 2 * M_PI);
      if (std::abs(offset) > M_PI / 2) ++turned;
      if (g == 0) fe.heading_offset_deg = offset * 180 / M_PI;
      frame_sum += dx;
      ++fe.matched;
    }
    for (bool used : est_used) result.false_positives += used ? 0 : 1;
    if (fe.people > 0 && fe.matched == 0) ++result.missing_frames;
    fe.mean_cm = fe.matched > 0 ? frame_sum / fe.matched * kCm : kNaN;
    result.per_frame.push_back(fe);
    result.per_frame_cm.push_back(fe.mean_cm);
  }
  for (const auto& [frame, rec] : est_frames) {
    (void)rec;
    if (gt_frames.find(frame) == gt_frames.end()) ++result.extra_frames;
  }

  const ErrorStats stats = Summarise(all);
  result.matched = stats.count;
  result.mean_cm = stats.mean_cm;
  result.std_cm = stats.std_cm;
  result.per_location_cm = stats.per_location_cm;
  result.per_location_std_cm = stats.per_location_std_cm;
  result.correct_fraction = stats.count > 0 ? static_cast<double>(correct) / stats.count : kNaN;
  result.turned_fraction = stats.count > 0 ? static_cast<double>(turned) / stats.count : kNaN;
  for (auto& [id, pe] : persons) {
    pe.errors = Summarise(per_person[id]);
    result.per_person.push_back(pe);
  }
  return result;
}

PooledEvaluation PoolEvaluations(const std::vector<const EvaluationResult*>& results) {
  PooledEvaluation p;
  double sum = 0, sum_sq = 0, turned = 0;
  for (const EvaluationResult* e : results) {
    if (e->matched == 0) continue;
    p.count += e->matched;
    sum += e->matched * e->mean_cm;
    sum_sq += e->matched * (e->std_cm * e->std_cm + e->mean_cm * e->mean_cm);
    turned += e->matched * e->turned_fraction;
  }
  if (p.count == 0) {
    p.mean_cm = p.std_cm = p.turned_fraction = std::numeric_limits<double>::quiet_NaN();
    return p;
  }
  p.mean_cm = sum / p.count;
  p.std_cm = std::sqrt(std::max(0.0, sum_sq / p.count - p.mean_cm * p.mean_cm));
  p.turned_fraction = turned / p.count;
  return p;
}

EvaluationResult EvaluateDataset(const std::filesystem::path& poses_path,
                                 const std::filesystem::path& dataset_dir,
                                 const EvaluationOptions& options) {
  const Dataset dataset = Dataset::Open(dataset_dir);
  if (!dataset.HasGroundTruth()) {
    throw std::runtime_error(dataset_dir.string() +
                             ": the dataset has no groundtruth.jsonl to evaluate against");
  }
  const std::vector<FrameRecord> ground_truth = dataset.LoadGroundTruth();
  const std::vector<FrameRecord> estimates = ReadFrameRecords(poses_path);
  return Evaluate(estimates, ground_truth, options);
}

std::string EvaluationResult::ToJson() const {
  json root = json::object();
  root["mean_cm"] = Number(mean_cm);
  root["std_cm"] = Number(std_cm);
  root["per_location_cm"] = LocationsJson(per_location_cm);
  root["per_location_std_cm"] = LocationsJson(per_location_std_cm);
  root["frames"] = frames;
  root["missing"] = missing;
  root["missing_frames"] = missing_frames;
  root["matched"] = matched;
  root["false_positives"] = false_positives;
  root["extra_frames"] = extra_frames;
  root["correct_fraction"] = Number(correct_fraction);
  root["correct_threshold_cm"] = Number(correct_threshold_cm);
  root["turned_fraction"] = Number(turned_fraction);
  json people = json::array();
  for (const PersonEvaluation& p : per_person) {
    people.push_back({{"id", p.id},
                      {"frames", p.frames},
                      {"missing", p.missing},
                      {"matched", p.errors.count},
                      {"mean_cm", Number(p.errors.mean_cm)},
                      {"std_cm", Number(p.errors.std_cm)},
                      {"per_location_cm", LocationsJson(p.errors.per_location_cm)},
                      {"per_location_std_cm", LocationsJson(p.errors.per_location_std_cm)}});
  }
  root["per_person"] = people;
  json frames_json = json::array();
  for (const FrameEvaluation& f : per_frame) {
    frames_json.push_back({{"frame", f.frame},
                           {"people", f.people},
                           {"matched", f.matched},
                           {"mean_cm", Number(f.mean_cm)}});
  }
  root["per_frame"] = frames_json;
  return root.dump();
}

std::string EvaluationResult::ToTable() const {
  std::ostringstream s;
  s << "pose error (Q10): " << Fixed1(mean_cm) << " (" << Fixed1(std_cm) << ") cm, mean (std) over "
    << matched << " matched person-frames in " << frames << " frames\n";
  s << "missing: " << missing << " person-frames without an estimate (" << missing_frames
    << " frames with none); false positives: " << false_positives;
  if (extra_frames > 0)
    s << "; " << extra_frames << " estimate frames without ground truth ignored";
  s << "\n";
  s << "correct (d_x < " << Fixed1(correct_threshold_cm) << " cm): "
    << (std::isfinite(correct_fraction) ? Fixed1(100.0 * correct_fraction) + " %"
                                        : std::string("n/a"))
    << "; turned front/back (shoulder line > 90 deg off): "
    << (std::isfinite(turned_fraction) ? Fixed1(100.0 * turned_fraction) + " %" : std::string("n/a"))
    << "\n\n";
  s << "per-location error, mean/std (cm):\n";
  s << "| |";
  for (const char* h : kTableHeader) s << " " << h << " |";
  s << "\n|---|";
  for (int i = 0; i < sq::kNumLocations; ++i) s << "---|";
  s << "\n";
  s << LocationRow("all", per_location_cm, per_location_std_cm);
  for (const PersonEvaluation& p : per_person) {
    s << LocationRow("id " + std::to_string(p.id), p.errors.per_location_cm,
                     p.errors.per_location_std_cm);
  }
  if (!per_person.empty()) {
    s << "\nper person: ";
    for (size_t i = 0; i < per_person.size(); ++i) {
      const PersonEvaluation& p = per_person[i];
      s << (i > 0 ? "; " : "") << "id " << p.id << " " << Fixed1(p.errors.mean_cm) << " ("
        << Fixed1(p.errors.std_cm) << ") cm, " << p.frames << " frames, " << p.missing
        << " missing";
    }
    s << "\n";
  }
  return s.str();
}

}  // namespace mvpose
