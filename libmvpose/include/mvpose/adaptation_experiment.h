// The three-step procedure as an experiment (docs/adaptation.md §7, the
// reference's Tables 5.4-5.7, method/results.md X6): on held-out scenes
// whose subjects differ from the generic model, recover the poses of a
// training part of each scene with the generic model, adapt the shape on
// frames chosen by each selection method (and with each optimiser), then
// recover the poses of the remaining test part with the generic, each
// adapted and the true shape (the tree re-rendered for each shape, the
// likelihoods kept). `mvpose experiment adaptation` runs it.
//
// Per scene and shape it reports:
// - the input pose error of the frames each selection method chose (the
//   generic recovery's error on them; Table 5.4 uses noisy ground truth
//   instead, here the poses are those the procedure really has);
// - the model vertex error (Q11) to the subject's true shape before and
//   after adaptation (Table 5.5), the adaptation time per optimiser;
// - the pose error on the test part per shape (Table 5.6), and with the
//   on-line adaptation of `mvpose run` (optional).
// The random selection is repeated; like the reference's Table 5.6, the
// test part is recovered with the repetition whose vertex error is closest
// to the repetitions' mean.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "mvpose/adapt/frame_selection.h"
#include "mvpose/adapt/shape_adaptation.h"
#include "mvpose/evaluation.h"
#include "mvpose/experiment.h"
#include "mvpose/pipeline.h"
#include "mvpose/sq/body.h"

namespace mvpose {

struct AdaptationExperimentOptions {
  std::filesystem::path out_dir;
  // Generated into out_dir/scenes.
  HeldOutScenes held_out;
  // The generic recovery of the training parts from an earlier run:
  // <generic_poses_dir>/<scene name>/poses-tracked.jsonl (the layout of
  // `mvpose experiment tracking --out DIR` on the same scenes); empty = run
  // it (written to out_dir/<scene>/poses-generic-train.jsonl).
  std::filesystem::path generic_poses_dir;
  // Frames [first, first + n * train_fraction) are the training part, the
  // rest the test part.
  double train_fraction = 0.5;
  // F, the frames to select.
  int adapt_frames = 8;
  std::vector<adapt::FrameSelectionMethod> selections = {
      adapt::FrameSelectionMethod::kOurs, adapt::FrameSelectionMethod::kLikelihood,
      adapt::FrameSelectionMethod::kRandom, adapt::FrameSelectionMethod::kNone};
  int random_repetitions = 3;
  // Optimisers compared on the frames `ours` selects (the first is the
  // one every selection method uses).
  std::vector<adapt::ShapeOptimizer> optimizers = {adapt::ShapeOptimizer::kSmd, adapt::ShapeOptimizer::kLbfgs};
  // Step 3 on the test part: with the generic model, the true shape, and
  // each selection method's shape. false = steps 1-2 only.
  bool recover = true;
  bool recover_true_shape = true;
  // Also `mvpose run --online-adapt` over the whole scene from the generic
  // model (on-line adaptation, docs/adaptation.md §7), evaluated on the
  // test part like the other recoveries (it has tracked the training part
  // before); its row is "on-line", its vertex error the shape in use at
  // the end.
  bool online = false;
  OnlineAdaptationOptions online_options;  // its frames are adapt_frames
  // Recognition configuration of every recovery (RunDataset, --mode track).
  PipelineConfig config;
  bool texture = true;
  bool use_true_masks = false;  // diagnostics
  // Frames of the training part considered for selection (evenly spread;
  // 0 = all).
  int max_candidate_frames = 0;
  std::uint32_t seed = 1;
  // The front/back test of every adaptation (AdaptOptions::twins; the
  // on-line run takes online_options.twins).
  bool twins = false;
  // The weight of E_o in every fit (adapt::ShapeObjectiveOptions::
  // outline_weight).
  double outline_weight = adapt::ShapeObjectiveOptions{}.outline_weight;

  bool IsValid(std::string* why = nullptr) const;
};

// One adapted shape of a scene.
struct AdaptationExperimentShape {
  std::string label;  // "ours", "likelihood", "random 2/3", "none", "ours + lbfgs"
  adapt::FrameSelectionMethod selection = adapt::FrameSelectionMethod::kOurs;
  adapt::ShapeOptimizer optimizer = adapt::ShapeOptimizer::kSmd;
  int repetition = 0;
  std::vector<int> selected_frames;
  // The generic recovery on the selected frames (Evaluate of those records).
  EvaluationResult input;
  double vertex_error_cm = 0;  // after adaptation, to the subject's true shape
  double objective_before = 0, objective_after = 0;  // of the fit (AdaptResult)
  double selection_seconds = 0, adaptation_seconds = 0;
  sq::BodyShape shape;
  std::filesystem::path file;  // the shape written
};

// The test-part recovery with one shape.
struct AdaptationExperimentRecovery {
  std::string label;  // "generic", "true shape", or an AdaptationExperimentShape label
  double vertex_error_cm = 0;
  EvaluationResult evaluation;
  double seconds = 0;
  std::filesystem::path file;  // the poses written
};

struct AdaptationExperimentScene {
  std::string name;
  std::filesystem::path dataset;
  std::string motion;
  int train_first = 0, train_end = 0, test_end = 0;  // frames [train_first, train_end), [train_end, test_end)
  double generic_vertex_error_cm = 0;                // the generic model to the subject's shape
  sq::BodyShape generic_shape, subject_shape;        // the recogniser's and the subject's
  EvaluationResult generic_train;                    // the generic recovery of the training part
  std::vector<AdaptationExperimentShape> shapes;
  std::vector<AdaptationExperimentRecovery> recoveries;
};

struct AdaptationExperimentReport {
  std::vector<AdaptationExperimentScene> scenes;
  std::vector<std::filesystem::path> written_files;
  // The tables (Markdown): per scene, then means over scenes.
  std::string ToMarkdown() const;
};

// Runs the experiment; writes per scene <out_dir>/<name>/ shape-*.json,
// poses-test-*.jsonl (and poses-generic-train.jsonl), and <out_dir>/table.md
// after every scene. Throws std::invalid_argument for invalid options,
// std::runtime_error for a dataset without ground truth or subject shapes,
// or a missing generic poses file.
AdaptationExperimentReport RunAdaptationExperiment(const RecognitionModel& generic,
                                                   const AdaptationExperimentOptions& options,
                                                   const std::function<void(const std::string&)>& progress = {});

}  // namespace mvpose
