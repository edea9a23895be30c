#include "mvpose/tracking/prediction.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace mvpose::tracking {
namespace {

// SplitMix64: independent, platform-independent streams per prediction.
std::uint64_t SplitMix(std::uint64_t& s) {
  std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}
double Uniform01(std::uint64_t& s) { return static_cast<double>(SplitMix(s) >> 11) * 0x1.0p-53; }
// Box-Muller (explicit, so the samples are the same on every platform).
double Normal(std::uint64_t& s) {
  const double u1 = 1.0 - Uniform01(s);  // (0, 1]
  const double u2 = Uniform01(s);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * std::numbers::pi * u2);
}

struct LocationPrior {
  LocationArray mean;
  std::array<double, sq::kNumLocations> sigma;
};

}  // namespace

bool PredictionOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (num_predictions < 0) return fail("num_predictions must be >= 0");
  if (!kalman.IsValid(why)) return false;
  if (!ik.IsValid(why)) return false;
  return true;
}

std::vector<int> SampleTrajectories(std::span<const double> scores, int n, std::uint64_t seed) {
  if (scores.empty()) throw std::invalid_argument("SampleTrajectories: no trajectories");
  double max = -std::numeric_limits<double>::infinity();
  for (double s : scores) {
    if (std::isnan(s) || s == std::numeric_limits<double>::infinity())
      throw std::invalid_argument("SampleTrajectories: a score is NaN or +infinity");
    max = std::max(max, s);
  }
  if (max == -std::numeric_limits<double>::infinity())
    throw std::invalid_argument("SampleTrajectories: every score is -infinity");
  std::vector<double> cumulative(scores.size());
  double sum = 0;
  for (std::size_t k = 0; k < scores.size(); ++k) cumulative[k] = (sum += std::exp(scores[k] - max));
  std::vector<int> out(std::max(0, n));
  std::uint64_t s = seed;
  for (int& o : out) {
    const double u = Uniform01(s) * sum;
    const auto it = std::upper_bound(cumulative.begin(), cumulative.end(), u);
    o = static_cast<int>(std::min<std::ptrdiff_t>(it - cumulative.begin(), static_cast<std::ptrdiff_t>(scores.size()) - 1));
  }
  return out;
}

std::vector<Prediction> PredictPoses(const sq::BodyShape& shape, std::span<const TrajectoryTrack> trajectories,
                                     const PredictionOptions& options, std::uint64_t seed,
                                     PredictionReport* report) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("PredictionOptions: " + why);
  if (trajectories.empty()) throw std::invalid_argument("PredictPoses: no trajectories");
  std::vector<double> scores;
  for (std::size_t k = 0; k < trajectories.size(); ++k) {
    if (trajectories[k].locations.empty())
      throw std::invalid_argument("PredictPoses: trajectory " + std::to_string(k) + " has no locations");
    if (!trajectories[k].last_pose.IsFinite())
      throw std::invalid_argument("PredictPoses: trajectory " + std::to_string(k) + " has a non-finite last pose");
    scores.push_back(trajectories[k].score);
  }
  const std::vector<int> drawn = SampleTrajectories(scores, options.num_predictions, seed);

  // The filters, once per distinct trajectory (the samples differ).
  std::map<int, LocationPrior> priors;
  for (int k : drawn) priors.emplace(k, LocationPrior{});
  std::vector<int> distinct;
  for (auto& [k, prior] : priors) distinct.push_back(k);
  tbb::parallel_for(std::size_t{0}, distinct.size(), [&](std::size_t d) {
    const TrajectoryTrack& tr = trajectories[distinct[d]];
    LocationPrior& prior = priors.at(distinct[d]);
    std::vector<Eigen::Vector3d> positions(tr.locations.size());
    for (int l = 0; l < sq::kNumLocations; ++l) {
      for (std::size_t f = 0; f < positions.size(); ++f) positions[f] = tr.locations[f][l];
      ConstantAccelerationKalman filter(options.kalman);
      filter.Filter(positions);
      double var = 0;
      prior.mean[l] = filter.Predict(&var, options.include_measurement_noise);
      prior.sigma[l] = std::sqrt(std::max(0.0, var));
    }
  });
  if (report) {
    report->distinct_trajectories = static_cast<int>(distinct.size());
    report->max_score = *std::max_element(scores.begin(), scores.end());
  }

  std::vector<Prediction> out(drawn.size());
  IkOptions ik = options.ik;
  ik.upper_body_only = true;
  auto predict = [&](std::size_t p) {
    const int k = drawn[p];
    const LocationPrior& prior = priors.at(k);
    std::uint64_t s = seed ^ (0xD1B54A32D192ED03ull * (p + 1));
    Prediction& pred = out[p];
    pred.trajectory = k;
    IkTargets targets;
    targets.joint_weights.fill(0.0);
    for (int l = 0; l < sq::kNumLocations; ++l) {
      Eigen::Vector3d x = prior.mean[l];
      if (options.sample_locations)
        for (int a = 0; a < 3; ++a) x[a] += prior.sigma[l] * Normal(s);
      pred.target[l] = x;
      targets.locations[l] = x;
      targets.location_weights[l] = 1.0;
    }
    const IkResult fit = FitPose(shape, targets, trajectories[k].last_pose.ToFullBody(), ik);
    pred.pose = fit.pose.UpperBody();
    pred.location_rms = fit.location_rms;
  };
  if (options.parallel) {
    tbb::parallel_for(std::size_t{0}, drawn.size(), predict);
  } else {
    for (std::size_t p = 0; p < drawn.size(); ++p) predict(p);
  }
  return out;
}

}  // namespace mvpose::tracking
