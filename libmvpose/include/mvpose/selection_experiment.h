// The frame-selection test of the reference's Table 5.4 (method/results.md
// E-FS, X4): on a held-out sequence, the ground-truth poses are perturbed by
// Gaussian noise, each selection method picks F frames from the noisy poses
// and the scene's images (adapt::SelectFrames, the generic model as the
// initial shape), and the metric is the mean pose vertex error
// (sq::PosedVertexError: the generic model in the noisy pose against the
// subject's true shape in the true pose) of the chosen frames; repeated over
// trials with fresh noise. `mvpose experiment selection` runs it.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "mvpose/adapt/frame_selection.h"
#include "mvpose/experiment.h"

namespace mvpose {

struct SelectionExperimentOptions {
  std::filesystem::path out_dir;
  // Generated into out_dir/scenes: one 200-frame scene, as the reference.
  HeldOutScenes held_out = [] {
    HeldOutScenes h;
    h.count = 1;
    h.frames = 200;
    return h;
  }();
  std::vector<adapt::FrameSelectionMethod> methods = {
      adapt::FrameSelectionMethod::kOurs, adapt::FrameSelectionMethod::kLikelihood,
      adapt::FrameSelectionMethod::kRandom, adapt::FrameSelectionMethod::kNone};
  int trials = 50;
  int adapt_frames = 8;  // F
  // The noise (the reference does not give its composition, results.md
  // open point 5): per trial and frame, N(0, sigma^2) on every root
  // coordinate and every joint angle of the full-body pose (theta_h fixed).
  double position_sigma_m = 0.03;
  double angle_sigma_deg = 6.0;
  int frame_step = 1;  // candidate frames: every frame_step-th frame with the person
  bool use_true_masks = false;
  std::uint32_t seed = 1;

  bool IsValid(std::string* why = nullptr) const;
};

struct SelectionTrial {
  int scene = 0;
  adapt::FrameSelectionMethod method = adapt::FrameSelectionMethod::kOurs;
  int trial = 0;
  std::vector<int> frames;  // dataset frames chosen
  double error_cm = 0;      // mean pose vertex error of those frames
  double spread_cm = 0;     // its std over those frames
  double all_frames_cm = 0;  // the same over every candidate frame of the trial
  double seconds = 0;       // the selection (precomputation and search)
};

struct SelectionExperimentReport {
  std::vector<HeldOutScene> scenes;
  std::vector<SelectionTrial> trials;
  int candidate_frames = 0;  // per scene, summed
  // Per method: mean (std over trials) of the chosen frames' error, as
  // Table 5.4 (`none`: every frame, mean (std over frames) as there),
  // the time per selection and the first trial's frames.
  std::string ToMarkdown() const;
};

// Writes out_dir/table.md and out_dir/trials.csv. `progress` gets one line
// per scene and method.
SelectionExperimentReport RunSelectionExperiment(const SelectionExperimentOptions& options,
                                                 const std::function<void(const std::string&)>& progress = {});

}  // namespace mvpose
