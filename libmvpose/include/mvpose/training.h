// Learning every distribution the recogniser needs for a tree from scenes
// with ground truth: by default the tree's own synthetic training scenes
// (fixed seeds, never a scene used for testing), or given datasets
// (`mvpose tree train FILE --data DIR...`). The result is stored beside the
// tree (RecognitionModel::LikelihoodsPathFor).
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "mvpose/exemplar/likelihood_training.h"
#include "mvpose/pipeline.h"
#include "mvpose/texture_cue.h"

namespace mvpose {

struct TreeTrainingOptions {
  // Given datasets with ground truth; empty = generate `scenes` synthetic
  // scenes into work_dir.
  std::vector<std::filesystem::path> datasets;
  int scenes = 3;
  int frames_per_scene = 24;
  int frame_step = 3;               // use every frame_step-th frame
  std::uint32_t first_seed = 70001;  // training seeds (tests and the demo use others)
  std::string cameras = "reference";
  int clutter = 2;
  // Motion capture for the training scenes: BVH files under
  // <shared_dir>/data/mocap when present, else procedural motion.
  std::filesystem::path shared_dir;
  std::filesystem::path work_dir;   // empty = a temporary folder, removed afterwards
  bool use_true_masks = false;      // the dataset's masks instead of background subtraction
  // The recogniser's configuration during training: PipelineConfig's
  // defaults but without the mask closing, the setting every tree's
  // likelihoods were learned and measured with (with the closing the
  // learned matching thresholds came out far more permissive;
  // docs/preprocessing.md §1).
  static PipelineConfig DefaultConfig() {
    PipelineConfig c;
    c.preprocess.background.closing_fraction = 0;
    return c;
  }
  PipelineConfig config = DefaultConfig();
  exemplar::LikelihoodTrainingOptions likelihood;
  // Rendering-verification classes: per frame the truth and up to
  // render_target_per_frame correct cascade hypotheses are targets, up to
  // render_nontarget_per_frame wrong ones non-targets. With render_optimised
  // all of them are also locally optimised, as the cascade does before its
  // final ranking, and labelled again by their distance to the truth after
  // it. Both are off by default: on two held-out scenes (tiny tree, 20
  // frames each) 5 correct targets per frame with optimisation lowered the
  // rank-1 front/back confusion (70 -> 45 % and 32 -> 21 %) but raised the
  // best-of-10 error after all stages (4.2 -> 8.7 cm, 9.6 -> 13.9 cm);
  // docs/local-optimisation.md.
  int render_target_per_frame = 0;
  int render_nontarget_per_frame = 60;
  bool render_optimised = false;
  double correct_distance = 0.10;   // d_x below which a hypothesis counts as correct
  int threads = 0;

  bool IsValid(std::string* why = nullptr) const;
};

struct TreeTrainingReport {
  std::vector<std::string> sources;  // datasets used
  int frames = 0;
  int views = 0;
  exemplar::LikelihoodTrainingReport exemplar;
  std::int64_t render_target = 0, render_nontarget = 0;
  double render_prior_target = 0;
  // Mean O_c of the true poses as they are, and of the target poses after
  // local optimisation (0 when there are none).
  double render_truth_mean = 0, render_optimised_target_mean = 0;
  std::int64_t render_optimised_targets = 0, render_optimised_nontargets = 0;
  TextureClassReport texture;
  double seconds = 0;
  std::string ToString() const;
};

// The BVH files under <shared_dir>/data/mocap (recursively), sorted; empty
// if shared_dir is empty or has no such folder.
std::vector<std::filesystem::path> MocapClips(const std::filesystem::path& shared_dir);

using TrainingProgress = std::function<void(const std::string& stage, int done, int total)>;

// Learns the matching, selection and rendering-verification likelihoods of
// `model` (whose likelihoods are replaced) and returns them.
exemplar::DensitySet TrainRecognitionModel(RecognitionModel* model, const TreeTrainingOptions& options,
                                           TreeTrainingReport* report = nullptr,
                                           const TrainingProgress& progress = {});

}  // namespace mvpose
