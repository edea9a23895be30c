// The local-optimisation test of docs/local-optimisation.md §3 on held-out
// scenes (the reference's Fig. 3.14): ground-truth upper-body poses are
// perturbed by N(0, Sigma) at several levels and locally optimised (E_s +
// mu E_p, Recogniser::OptimisePoses) against the scene's own edges, with
// its clutter, shadows and the generic body model; the pose error (Q10)
// against the true locations before and after, per level and per bin of
// the input error. `mvpose experiment optimisation` runs it.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "mvpose/experiment.h"
#include "mvpose/pipeline.h"

namespace mvpose {

struct OptimisationExperimentOptions {
  std::filesystem::path out_dir;
  // Generated into out_dir/scenes.
  HeldOutScenes held_out = [] {
    HeldOutScenes h;
    h.count = 2;
    h.frames = 60;
    return h;
  }();
  PipelineConfig config;  // pre-processing and optimise.* (the optimiser)
  bool use_true_masks = false;
  int frame_step = 6;  // every frame_step-th frame of a scene
  // Noise levels: per level k, every angle gets N(0, (k unit_angle_deg)^2)
  // and every coordinate of the root N(0, (k unit_position_m)^2). Level 0:
  // the true pose itself (its error is the generic model's misfit to the subject).
  std::vector<double> levels = {0, 1, 2, 3, 4, 6};
  double unit_position_m = 0.01;
  double unit_angle_deg = 2.0;
  int trials = 8;  // perturbations per frame and level (level 0: one)
  std::uint32_t seed = 1;
  double bin_cm = 5;  // width of the input-error bins of the second table

  bool IsValid(std::string* why = nullptr) const;
};

struct OptimisationTrial {
  int scene = 0;
  int frame = 0;
  double level = 0;
  double before_cm = 0;  // (Q10) of the input against the true locations
  double after_cm = 0;   // of its optimised pose
};

struct OptimisationExperimentReport {
  std::vector<HeldOutScene> scenes;
  std::vector<OptimisationTrial> trials;
  int frames = 0;                // frames used (with a person blob and its truth)
  int frames_without_person = 0;  // sampled frames without a blob matched to the truth
  double seconds = 0;            // optimisation time, all trials
  double bin_cm = 5;
  // Per level: trials, mean error before and after, share of trials the
  // optimisation improved; then the same per bin of the input error.
  std::string ToMarkdown() const;
};

// Writes out_dir/table.md (ToMarkdown), out_dir/trials.csv (one line per
// trial) and out_dir/optimisation.png (mean error after against before,
// per level, with the diagonal). `progress` gets one line per scene.
OptimisationExperimentReport RunOptimisationExperiment(const RecognitionModel& model,
                                                       const OptimisationExperimentOptions& options,
                                                       const std::function<void(const std::string&)>& progress = {});

}  // namespace mvpose
