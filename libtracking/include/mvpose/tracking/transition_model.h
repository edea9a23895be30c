// The motion prior of the tracker, method/tracking.md (T4): the transition
// likelihood p(s_t | s_{t-1}) from the magnitudes of the 3D displacements
// of the body locations between consecutive frames (cm per frame at the
// model's frame rate, 20 Hz by default):
//
//   p = p(d_torso) * prod_{side} p(d_sh) p(d_elb | bin(d_sh)) p(d_wr | bin(d_elb))
//
// Left and right arms share their densities (pooled training data; the
// method leaves this open, tracking.md open point 3). The head does not
// enter. The 4 conditioning bins of the elbow (wrist) density are limited
// by the quartiles of the training shoulder (elbow) displacements, so that
// each bin holds a quarter of the data. Densities are fine histograms per
// cm, lightly smoothed, mixed with a small uniform floor so that the log
// never diverges. Learned from motion capture retargeted to the generic
// model (retarget.h) or from any MotionSequence; saved as a small JSON file
// with its provenance.
//
// An optional walking-direction term extends (T4) (see docs/tracking.md):
// people mostly move the way their chest faces. alpha in [0, pi] is the
// angle between the horizontal displacement of the torso centre over the
// frame pair and the facing direction (the horizontal normal of the
// shoulder line, summed over both states, pointing to the front of the
// body); its density is learned per bin of the horizontal torso speed
// from the same motion, with Gaussian noise on every frame's torso
// position (the frame-to-frame jitter of recovered poses), so that slow,
// noisy displacements carry little weight. It separates a state from its
// front/back-turned twin, which (T4) and silhouettes cannot tell apart.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <random>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/tracking/motion.h"

namespace mvpose::tracking {

// The 8 sq::Location positions of a state (world, metres), by sq::Location.
using LocationArray = std::array<Eigen::Vector3d, sq::kNumLocations>;

inline constexpr int kNumConditionBins = 4;

// A density over a displacement magnitude d >= 0 (cm): a histogram of
// `density.size()` bins of width `bin_width_cm` from 0 (values per cm),
// evaluated by linear interpolation between bin centres (constant below
// the first centre). Beyond the last bin it is `floor` (per cm).
struct DisplacementDensity {
  double bin_width_cm = 0.25;
  std::vector<double> density;  // per cm, > 0
  double floor = 1e-5;          // per cm, the tail value
  long long samples = 0;            // training samples behind it
  std::vector<double> log_density;  // log of `density` (UpdateLog())
  void UpdateLog();
  double LogDensity(double d_cm) const;
};

// A density over the walking-direction angle alpha in [0, pi] (radians):
// a histogram of `density.size()` bins of width `bin_width_rad` (values
// per radian, > 0, floor included), linear between bin centres.
struct HeadingDensity {
  double bin_width_rad = 0;
  std::vector<double> density;
  long long samples = 0;
  std::vector<double> log_density;
  void UpdateLog();
  double LogDensity(double alpha) const;
};

inline constexpr int kNumHeadingBins = 4;

struct TransitionTrainingOptions {
  double fps = 20.0;            // frame rate of the displacements (Hz)
  double bin_width_cm = 0.25;   // histogram bin width
  double max_cm = 30.0;         // histogram support [0, max_cm)
  double smoothing_sigma_cm = 0.5;   // Gaussian smoothing of the histograms (0 = none)
  // The density is (1 - floor_weight) * histogram + floor_weight * uniform
  // on [0, max_cm); beyond max_cm it is floor_weight / max_cm.
  double floor_weight = 1e-3;

  // The walking-direction term (learned unless heading = false): bins of
  // the horizontal torso speed (upper limits of the first three, cm per
  // frame, increasing), angle histogram bin width and Gaussian smoothing
  // (degrees), the weight of the uniform floor (people also side-step and
  // back up), and the noise added to each frame's torso position (cm per
  // horizontal axis, seeded: training is deterministic).
  bool heading = true;
  std::array<double, kNumHeadingBins - 1> heading_speed_limits_cm = {1.0, 2.5, 4.0};
  double heading_bin_deg = 5.0;
  double heading_smoothing_deg = 5.0;
  double heading_floor_weight = 0.05;
  double heading_position_noise_cm = 2.0;
  std::uint32_t heading_noise_seed = 1;

  bool IsValid(std::string* why = nullptr) const;
};

// Where a model came from (stored in its JSON file).
struct TransitionProvenance {
  struct Source {
    std::string name;     // e.g. "cmu-iclone/002_01.bvh"
    int frames = 0;       // frames used (at the model's rate)
  };
  std::vector<Source> sources;
  std::string method;     // how the locations were obtained, e.g. retargeting to the generic model
  long long total_frames = 0;
  long long displacement_pairs = 0;  // consecutive frame pairs (per location)
};

class TransitionModel {
 public:
  // Densities, in storage order.
  enum Density : int {
    kTorso = 0,
    kShoulder = 1,
    kElbowGivenShoulder = 2,  // + bin (0..3)
    kWristGivenElbow = 6,     // + bin (0..3)
  };
  static constexpr int kNumDensities = 10;

  TransitionModel() = default;

  double fps() const { return fps_; }
  // Upper limits (cm) of the first three conditioning bins, increasing.
  const std::array<double, kNumConditionBins - 1>& shoulder_limits_cm() const { return shoulder_limits_cm_; }
  const std::array<double, kNumConditionBins - 1>& elbow_limits_cm() const { return elbow_limits_cm_; }
  const DisplacementDensity& density(int index) const { return densities_.at(index); }
  const TransitionProvenance& provenance() const { return provenance_; }
  const TransitionTrainingOptions& training_options() const { return options_; }
  bool empty() const { return densities_[0].density.empty(); }

  // Conditioning bin (0..3) of a displacement given the limits.
  static int BinOf(double d_cm, const std::array<double, kNumConditionBins - 1>& limits);

  // log p(s_t | s_{t-1}) (T4) from the locations of the two states (metres;
  // the displacements are converted to cm). The density unit is 1/cm^7.
  double LogTransition(const LocationArray& locations_prev, const LocationArray& locations_next) const;
  // The same from the 7 magnitudes (cm): torso, left sh/elb/wr, right sh/elb/wr.
  double LogTransitionFromDisplacements(double torso, double left_shoulder, double left_elbow,
                                        double left_wrist, double right_shoulder, double right_elbow,
                                        double right_wrist) const;
  // weight * LogTransition(prev[i], next[j]) for every pair: |prev| x |next|
  // (the λ-weighted table of the List Viterbi, list_viterbi.h). Parallel
  // over rows (TBB).
  // With heading_weight > 0 each entry is
  // weight * (LogTransition + heading_weight * LogHeading).
  Eigen::MatrixXf LogTransitionMatrix(std::span<const LocationArray> prev,
                                      std::span<const LocationArray> next, double weight = 1.0,
                                      double heading_weight = 0.0) const;

  // The walking-direction term (see the top of this file).
  bool has_heading() const { return !heading_[0].density.empty(); }
  // log p(alpha | speed bin) of the frame pair (per radian); 0 without a
  // heading model.
  double LogHeading(const LocationArray& locations_prev, const LocationArray& locations_next) const;
  // log p(alpha | bin of speed_cm) (per radian); 0 without a heading model.
  double LogHeading(double alpha, double speed_cm) const;
  // alpha (radians, in [0, pi]) and the horizontal torso speed (cm per
  // frame) of a frame pair. A pair without displacement or without a
  // shoulder line gives alpha = pi / 2.
  static double HeadingAngle(const LocationArray& locations_prev, const LocationArray& locations_next,
                             double* speed_cm = nullptr);
  // The angle (radians, in [0, pi]) between a horizontal `motion` and the
  // front of `locations` (the horizontal normal of its shoulder line);
  // pi / 2 without motion or shoulder line.
  static double FacingAngle(const LocationArray& locations, const Eigen::Vector3d& motion);
  const std::array<double, kNumHeadingBins - 1>& heading_speed_limits_cm() const { return heading_limits_cm_; }
  const HeadingDensity& heading_density(int bin) const { return heading_.at(bin); }

  // JSON form ("format": "mvpose.transition_model", "version": 2, which
  // adds the optional "heading" object; version 1 files load without the
  // heading term). FromJson
  // throws std::runtime_error naming `source` and the key for a malformed
  // or inconsistent file.
  std::string ToJson() const;
  static TransitionModel FromJson(std::string_view json_text, std::string_view source = "<string>");
  static TransitionModel Read(const std::filesystem::path& path);

 private:
  friend class TransitionModelTrainer;
  double fps_ = 20.0;
  std::array<double, kNumConditionBins - 1> shoulder_limits_cm_{};
  std::array<double, kNumConditionBins - 1> elbow_limits_cm_{};
  std::array<DisplacementDensity, kNumDensities> densities_;
  std::array<double, kNumHeadingBins - 1> heading_limits_cm_{};
  std::array<HeadingDensity, kNumHeadingBins> heading_;
  TransitionProvenance provenance_;
  TransitionTrainingOptions options_;
};

// Collects displacements and builds a model. Sequences must be at the
// options' frame rate (std::invalid_argument otherwise, within 1%).
class TransitionModelTrainer {
 public:
  explicit TransitionModelTrainer(const TransitionTrainingOptions& options = {});
  // Consecutive frames of `frames` (their 8 locations) give one sample per
  // density; `name` goes into the provenance.
  void AddLocations(std::span<const LocationArray> frames, const std::string& name);
  void AddSequence(const MotionSequence& sequence);  // name = sequence.source
  void set_method(std::string method) { method_ = std::move(method); }
  long long num_pairs() const { return static_cast<long long>(torso_.size()); }
  // std::runtime_error if fewer than 4 frame pairs were added.
  TransitionModel Build() const;

 private:
  TransitionTrainingOptions options_;
  std::string method_ = "MotionSequence locations";
  std::vector<double> torso_;
  std::vector<double> shoulder_, elbow_, wrist_;  // both sides, paired by index
  std::vector<double> heading_angle_, heading_speed_;  // with position noise
  std::mt19937 noise_rng_;  // the torso-position noise, seeded by heading_noise_seed
  TransitionProvenance provenance_;
};

// Training from BVH files: each file is read, retargeted to the generic
// model (RetargetOptions with fps = options.fps; the subject's locations
// from its part frames, no model fit), and added. `progress` (optional) is
// called before each file with (index, count, path). Throws what ReadBvh /
// Retarget throw, naming the file. Source names are "<folder>/<file>".
TransitionModel TrainTransitionModelFromBvh(
    std::span<const std::filesystem::path> bvh_files, const TransitionTrainingOptions& options = {},
    const std::function<void(int, int, const std::filesystem::path&)>& progress = {});

// The project's default model (libtracking/resources/motion.json, trained
// on the CMU clips of the shared motion capture by `mvpose motion train`),
// embedded in the library. std::runtime_error if the library was built
// without it.
const TransitionModel& DefaultTransitionModel();

}  // namespace mvpose::tracking
