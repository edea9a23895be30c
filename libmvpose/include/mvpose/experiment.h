// The tracking experiment of docs/tracking.md §7 (the reference's Table
// 4.1): on held-out scenes with ground truth, the pose error of detections
// only, detections + predictions (one `mvpose run --mode track` with
// --detections-only-out) and the PAPF baseline (`mvpose run --tracker
// papf`), per scene and pooled over all person-frames, with an
// error-over-time plot per scene. `mvpose experiment tracking` runs it.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "mvpose/evaluation.h"
#include "mvpose/pipeline.h"
#include "mvpose/records.h"
#include "mvpose/synth.h"

namespace mvpose {

// The held-out scenes of an experiment (`mvpose experiment ...`): given
// datasets with ground truth, or `count` generated ones.
struct HeldOutScenes {
  // Held-out datasets with ground truth; empty = `count` scenes generated
  // into a folder (seeds first_seed.., never those of tree training).
  std::vector<std::filesystem::path> datasets;
  int count = 6;
  int frames = 100;
  std::uint32_t first_seed = 91001;
  int clutter = 2;
  std::string cameras = "reference";
  // <shared_dir>/data/mocap/*.bvh: generated scenes alternate procedural
  // motion (walking, turns, gestures) and these clips; none = procedural.
  std::filesystem::path shared_dir;
  int threads = 0;  // scene generation (0 = all cores)

  bool IsValid(std::string* why = nullptr) const;
};

struct HeldOutScene {
  std::filesystem::path dataset;
  std::string name;    // "<i>-<folder name>": the experiment's output folder of the scene
  std::string motion;  // "procedural", the clip's file name, or "given"
};

// The scenes of `scenes`: the given datasets, or the generated ones in
// <generate_dir>/scene<i>, generated unless a scene generated with the
// same seed and frame count is there already (SceneReuseMismatch; another
// one is refused with std::runtime_error). `progress` gets one line per
// scene.
std::vector<HeldOutScene> PrepareHeldOutScenes(const HeldOutScenes& scenes, const std::filesystem::path& generate_dir,
                                               const std::function<void(const std::string&)>& progress = {});

// The dataset of a held-out scene; std::runtime_error naming it when it
// has no groundtruth.jsonl (every experiment needs ground truth).
Dataset OpenHeldOutScene(const HeldOutScene& scene);

struct TrackingExperimentOptions {
  std::filesystem::path out_dir;
  // Generated into out_dir/scenes.
  HeldOutScenes held_out;
  // Recognition configuration of both trackers (RunDataset, RunPapf).
  PipelineConfig config;
  bool texture = true;
  bool papf = true;
  int papf_particles = 200;
  bool use_true_masks = false;  // diagnostics: the datasets' masks instead of background subtraction

  bool IsValid(std::string* why = nullptr) const;
};

// One tracker's result on one scene.
struct TrackingExperimentRun {
  EvaluationResult evaluation;  // its turned_fraction: the front/back confusion
  double seconds = 0;
};

struct TrackingExperimentScene {
  std::string name;
  std::filesystem::path dataset;
  std::string motion;  // "procedural" or the clip's file name
  // Range of the true heading over the sequence (unwrapped, degrees): 360
  // and more is a full turn.
  double turn_degrees = 0;
  int frames = 0;
  TrackingExperimentRun detections, predictions, papf;
  bool has_papf = false;
};

struct TrackingExperimentReport {
  std::vector<TrackingExperimentScene> scenes;
  // Pooled over the person-frames of all scenes: mean and std (cm).
  using Pooled = PooledEvaluation;
  Pooled detections, predictions, papf;
  bool has_papf = false;
  std::vector<std::filesystem::path> written_files;

  // The table (Markdown): one row per scene and tracker, then the pooled rows.
  std::string ToMarkdown() const;
};

// Range of the unwrapped heading of the first ground-truth person (degrees).
double HeadingRangeDegrees(const std::vector<FrameRecord>& ground_truth);

// The heading over time (ShoulderHeading, degrees): `frame` and `truth`
// for every frame with a ground-truth person (its first person),
// unwrapped; per evaluation of an estimate file against this ground truth
// (Evaluate), the truth's value plus the frame's heading_offset_deg (NaN
// where that person is not matched), so an estimate turned front to back
// lies 180 degrees off the truth's line and one that follows a turn stays
// on it.
struct HeadingSeries {
  std::vector<int> frame;
  std::vector<double> truth;
  std::vector<std::vector<double>> estimates;  // one per estimate file, same length as frame
};
HeadingSeries HeadingsOverTime(const std::vector<FrameRecord>& ground_truth,
                               const std::vector<const EvaluationResult*>& evaluations);

// Why an existing dataset cannot stand for the scene `options` would
// generate ("" = it can): the seed and frame count its generator recorded
// must be the options' (a motion clip shorter than the frames asked for
// writes fewer frames); without that record, its frame count must match.
std::string SceneReuseMismatch(const DatasetInfo& existing, const SynthOptions& options);

// Runs the experiment; writes per scene <out_dir>/<name>/poses-*.jsonl,
// error.png and heading.png (HeadingsOverTime), and <out_dir>/table.md. `progress` gets one line per step.
// Throws std::invalid_argument for invalid options, std::runtime_error
// for a dataset without ground truth.
TrackingExperimentReport RunTrackingExperiment(const RecognitionModel& model, const TrackingExperimentOptions& options,
                                               const std::function<void(const std::string&)>& progress = {});

}  // namespace mvpose
