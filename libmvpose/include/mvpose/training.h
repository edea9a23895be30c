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
  PipelineConfig config;
  exemplar::LikelihoodTrainingOptions likelihood;
  int render_nontarget_per_frame = 60;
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
