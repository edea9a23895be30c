// Evaluation of recognised poses against ground truth (docs/datasets.md,
// "Evaluation"): the pose error (method/superquadric.md (Q10)), i.e. the
// mean over the 8 locations B of the 3D distance between estimate and
// ground truth, per matched person and frame, summarised per sequence as
// mean (std) in cm and per location as in Table 4.2 of method/results.md.
//
// Protocol, per ground-truth frame: estimates and ground-truth people are
// matched one to one by the distance of their torso locations, greedily in
// ascending distance, pairs farther apart than match_radius_m not matched
// (ids are not used: the recogniser's ids are its own). A ground-truth
// person without a match counts as missing and does not enter the error
// statistics; an estimate without a match is a false positive. Estimates
// of frames that have no ground truth are ignored (counted in
// extra_frames). Standard deviations are population std (divide by n)
// over the matched person-frames.
#pragma once

#include <array>
#include <limits>
#include <filesystem>
#include <string>
#include <vector>

#include "mvpose/records.h"
#include "mvpose/sq/kinematics.h"

namespace mvpose {

struct EvaluationOptions {
  double match_radius_m = 1.0;        // max torso distance of a match
  double correct_threshold_m = 0.10;  // "correct": d_x < 10 cm (method/superquadric.md §6)

  bool IsValid(std::string* why = nullptr) const;
};

// Statistics of one set of matched person-frames (a sequence, one person).
struct ErrorStats {
  int count = 0;                                                // matched person-frames
  double mean_cm = 0;                                           // NaN if count == 0
  double std_cm = 0;                                            // NaN if count == 0
  std::array<double, sq::kNumLocations> per_location_cm{};      // by sq::Location
  std::array<double, sq::kNumLocations> per_location_std_cm{};  // by sq::Location
};

struct PersonEvaluation {
  int id = 0;       // ground-truth person id
  int frames = 0;   // ground-truth frames in which the person appears
  int missing = 0;  // of those, frames without a matched estimate
  ErrorStats errors;
};

struct FrameEvaluation {
  int frame = 0;
  int people = 0;  // ground-truth people in the frame
  int matched = 0;
  double mean_cm = 0;  // mean pose error of the matched people; NaN if none
  // ShoulderHeading of the estimate matched to the frame's first
  // ground-truth person minus the truth's, wrapped to [-180, 180] degrees
  // (beyond +-90: turned front/back); NaN if that person is not matched.
  double heading_offset_deg = std::numeric_limits<double>::quiet_NaN();
};

// Direction (radians, atan2 in the ground plane) of a person's shoulder
// line, right to left shoulder: the heading of the "turned" count and of
// heading plots.
double ShoulderHeading(const PersonRecord& person);

struct EvaluationResult {
  double mean_cm = 0;  // (Q10) over all matched person-frames; NaN if none
  double std_cm = 0;
  std::array<double, sq::kNumLocations> per_location_cm{};      // by sq::Location
  std::array<double, sq::kNumLocations> per_location_std_cm{};  // by sq::Location
  int frames = 0;                                               // ground-truth frames
  int missing = 0;              // ground-truth person-frames without a matched estimate
  int missing_frames = 0;       // ground-truth frames with people but no matched estimate at all
  int matched = 0;              // matched person-frames
  int false_positives = 0;      // unmatched estimates in ground-truth frames
  int extra_frames = 0;         // estimate frames without ground truth (ignored)
  double correct_fraction = 0;  // matched estimates with d_x < correct_threshold_m; NaN if none
  double correct_threshold_cm = 10;
  // Matched estimates whose shoulder line (left to right shoulder, in the
  // ground plane) is turned by more than 90 degrees from the truth's: the
  // front/back confusion of silhouettes; NaN if none matched.
  double turned_fraction = 0;
  std::vector<double>
      per_frame_cm;  // per ground-truth frame (in frame order), NaN if nothing matched
  std::vector<FrameEvaluation> per_frame;
  std::vector<PersonEvaluation> per_person;  // by ground-truth id, ascending

  // {"mean_cm", "std_cm", "per_location_cm": {"torso": ..., ...},
  //  "per_location_std_cm": {...}, "frames", "missing", "missing_frames",
  //  "matched", "false_positives", "extra_frames", "correct_fraction",
  //  "correct_threshold_cm", "turned_fraction", "per_person": [...],
  //  "per_frame": [...]};
  // NaN is written as null. One line, no trailing newline.
  std::string ToJson() const;
  // Human-readable: the sequence line "mean (std) cm" and the per-location
  // table in the column order of method/results.md Table 4.2 (torso, head,
  // r.sh, r.elb, r.wrist, l.sh, l.elb, l.wrist; mean/std), then one row
  // per ground-truth person.
  std::string ToTable() const;
};

// Throws std::invalid_argument for invalid options or a frame number that
// occurs twice in either list.
EvaluationResult Evaluate(const std::vector<FrameRecord>& estimates,
                          const std::vector<FrameRecord>& ground_truth,
                          const EvaluationOptions& options = {});

// Several evaluations pooled over their matched person-frames: each adds
// its matched count with its own mean, std and turned fraction. Without
// any match the mean, std and turned fraction are NaN.
struct PooledEvaluation {
  int count = 0;
  double mean_cm = 0, std_cm = 0;
  double turned_fraction = 0;
};
PooledEvaluation PoolEvaluations(const std::vector<const EvaluationResult*>& results);

// Reads `poses_path` (poses.jsonl) and the ground truth of the dataset at
// `dataset_dir` (which must have groundtruth.jsonl) and evaluates them.
EvaluationResult EvaluateDataset(const std::filesystem::path& poses_path,
                                 const std::filesystem::path& dataset_dir,
                                 const EvaluationOptions& options = {});

}  // namespace mvpose
