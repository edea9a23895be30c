// `mvpose experiment tracking`: the Table 4.1-style comparison of
// detections only, detections + predictions and the PAPF on held-out scenes;
// `mvpose experiment adaptation`: the three-step procedure (Tables 5.4-5.6);
// `mvpose experiment optimisation`: local optimisation from perturbed ground
// truth (Fig. 3.14); `mvpose experiment selection`: frame selection from
// noisy ground truth (Table 5.4).
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <tbb/global_control.h>

#include "commands.h"
#include "mvpose/adaptation_experiment.h"
#include "mvpose/experiment.h"
#include "mvpose/optimisation_experiment.h"
#include "mvpose/selection_experiment.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/pipeline.h"
#include "mvpose/sq/body.h"

namespace mvpose::cli {
namespace {

// The options both experiments share.
struct CommonArgs {
  std::string tree;
  std::string out;
  std::string shape;
  std::string shared;
  std::string config;
  std::vector<std::string> set;
  std::vector<std::string> data;
  HeldOutScenes held_out;
  bool no_texture = false;
  bool true_masks = false;
  int threads = 0;
};

// `recognition`: the options of experiments that recognise (tree, configuration, texture).
void AddCommonOptions(CLI::App* cmd, CommonArgs* a, bool recognition = true) {
  if (recognition)
    cmd->add_option("--tree", a->tree, "Exemplar tree with its likelihoods (`mvpose tree build`)")
        ->required()
        ->check(CLI::ExistingFile);
  cmd->add_option("--out", a->out, "Output folder")->required();
  cmd->add_option("--data", a->data, "Held-out datasets with ground truth instead of generated scenes")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--scenes", a->held_out.count, "Generated scenes")->capture_default_str();
  cmd->add_option("--frames", a->held_out.frames, "Frames per generated scene")->capture_default_str();
  cmd->add_option("--first-seed", a->held_out.first_seed,
                  "Seed of the first generated scene (keep away from the tree's training seeds 70001..)")
      ->capture_default_str();
  cmd->add_option("--clutter", a->held_out.clutter, "Clutter level of generated scenes (0..3)")->capture_default_str();
  cmd->add_option("--cameras", a->held_out.cameras, "Camera rig of generated scenes ('reference' or 'ring:N')")
      ->capture_default_str();
  cmd->add_option("--shared", a->shared, "Folder with data/mocap/*.bvh (default: $MVPOSE_SHARED_DIR)");
  cmd->add_flag("--true-masks", a->true_masks,
                "Use the datasets' true foreground masks instead of background subtraction (diagnostics)");
  if (recognition) {
    cmd->add_flag("--no-texture", a->no_texture, "Shape cue only (as `mvpose run --no-texture`)");
    cmd->add_option("--config", a->config, "Configuration JSON ({\"key\": value, ...})")->check(CLI::ExistingFile);
    cmd->add_option("--set", a->set, "Override one configuration value, key=value (repeatable)");
  }
  cmd->add_option("--threads", a->threads, "Worker threads (0 = all cores)")->capture_default_str();
}

HeldOutScenes HeldOut(const CommonArgs& a) {
  HeldOutScenes h = a.held_out;
  for (const std::string& d : a.data) h.datasets.emplace_back(d);
  h.shared_dir = a.shared.empty() ? DefaultSharedDir() : std::filesystem::path(a.shared);
  h.threads = a.threads;
  return h;
}

}  // namespace

CLI::App* AddExperimentCommand(CLI::App& app, Runner* run) {
  struct Args {
    CommonArgs common;
    TrackingExperimentOptions options;
    bool no_papf = false;
  };
  auto a = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand("experiment", "Reproducible experiments on held-out synthetic scenes");
  CLI::App* tracking = cmd->add_subcommand(
      "tracking",
      "Detections only vs detections + predictions (one `mvpose run --mode track`) vs the PAPF baseline\n"
      "(`mvpose run --tracker papf`) on held-out scenes with ground truth, like the reference's Table 4.1\n"
      "(docs/tracking.md §7). Generates the scenes unless --data is given (seeds from --first-seed; even\n"
      "scenes procedural motion with turns, odd scenes motion capture when $MVPOSE_SHARED_DIR or --shared\n"
      "has data/mocap), then writes per scene OUT/<scene>/poses-{tracked,detections,papf}.jsonl and\n"
      "error.png (error over time) and heading.png (true and estimated heading over time), and OUT/table.md\n"
      "(per scene and pooled mean (std) in cm).");
  cmd->require_subcommand(1);
  AddCommonOptions(tracking, &a->common);
  tracking->add_option("--particles", a->options.papf_particles, "PAPF particles per layer")->capture_default_str();
  tracking->add_flag("--no-papf", a->no_papf, "Leave out the PAPF baseline");
  tracking->add_option("--shape", a->common.shape, "Body shape JSON of the recogniser (default: the generic model)")
      ->check(CLI::ExistingFile);

  struct AdaptArgs {
    CommonArgs common;
    AdaptationExperimentOptions options;
    std::string generic_poses;
    std::vector<std::string> selections = {"ours", "likelihood", "random", "none"};
    std::vector<std::string> optimizers = {"smd", "lbfgs"};
    bool no_recover = false;
    bool no_true_shape = false;
  };
  auto b = std::make_shared<AdaptArgs>();
  CLI::App* adaptation = cmd->add_subcommand(
      "adaptation",
      "The three-step procedure on held-out scenes whose subjects differ from the generic model, like the\n"
      "reference's Tables 5.4-5.6 (docs/adaptation.md §7): (1) recover the poses of the training part of\n"
      "each scene (the first --train-fraction of its frames) with the generic model, or read them from\n"
      "--generic-poses; (2) select F frames with each selection method and adapt the shape (and, on the\n"
      "frames `ours` selects, with each optimiser); (3) recover the test part with the generic, the true\n"
      "and each method's shape (the tree re-rendered for the shape). Writes per scene OUT/<scene>/\n"
      "shape-*.json and poses-test-*.jsonl, and OUT/table.md: the input pose error of the selected frames,\n"
      "the model vertex error after adaptation, and the test pose error per shape.");
  AddCommonOptions(adaptation, &b->common);
  adaptation->add_option("--generic-poses", b->generic_poses,
                         "The output folder of `mvpose experiment tracking` on the same scenes: its "
                         "<scene>/poses-tracked.jsonl is the generic recovery (step 1 is skipped)")
      ->check(CLI::ExistingDirectory);
  adaptation->add_option("--train-fraction", b->options.train_fraction,
                         "Fraction of each scene's frames in the training part (the rest is the test part)")
      ->capture_default_str();
  adaptation->add_option("--adapt-frames", b->options.adapt_frames, "F, the frames to select")
      ->capture_default_str();
  adaptation->add_option("--selections", b->selections, "Selection methods (ours, likelihood, random, none)")
      ->capture_default_str()
      ->check(CLI::IsMember({"ours", "likelihood", "random", "none"}));
  adaptation->add_option("--repetitions", b->options.random_repetitions, "Repetitions of the random selection")
      ->capture_default_str();
  adaptation->add_option("--optimizers", b->optimizers,
                         "Optimisers (smd, lbfgs, simplex): the first adapts for every selection method, the others "
                         "are compared on the frames `ours` selects")
      ->capture_default_str()
      ->check(CLI::IsMember({"smd", "lbfgs", "simplex"}));
  adaptation->add_option("--max-candidates", b->options.max_candidate_frames,
                         "Consider at most this many frames of the training part (evenly spread; 0 = all)")
      ->capture_default_str();
  adaptation->add_option("--seed", b->options.seed, "Seed of the selection and the optimiser")->capture_default_str();
  adaptation->add_option("--outline-weight", b->options.outline_weight,
                         "Weight of E_o, the reverse contour term, in every fit (`mvpose adapt --outline-weight`)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  adaptation->add_flag("--twins", b->options.twins,
                       "Front/back test at every adaptation (`mvpose adapt --twins`; with --online also on-line)");
  adaptation->add_flag("--no-recover", b->no_recover, "Steps 1-2 only (no recovery of the test parts)");
  adaptation->add_flag("--no-true-shape", b->no_true_shape, "Step 3 without the true shape");
  adaptation->add_flag("--online", b->options.online,
                       "Also run each scene from its first frame with on-line adaptation (`mvpose run "
                       "--online-adapt`) and evaluate its test part");
  adaptation->add_option("--online-start", b->options.online_options.start,
                         "On-line adaptation: first check after this many frames")
      ->capture_default_str();
  adaptation->add_option("--online-every", b->options.online_options.every,
                         "On-line adaptation: frames between checks")
      ->capture_default_str();

  struct OptimiseArgs {
    CommonArgs common;
    OptimisationExperimentOptions options;
  };
  auto o = std::make_shared<OptimiseArgs>();
  o->common.held_out = o->options.held_out;
  CLI::App* optimisation = cmd->add_subcommand(
      "optimisation",
      "Local optimisation from perturbed ground truth on held-out scenes, like the reference's Fig. 3.14\n"
      "(docs/local-optimisation.md §3): every --step-th frame's true upper-body pose is perturbed --trials\n"
      "times per noise level (level k: N(0, (k cm)^2) per root coordinate, N(0, (2k deg)^2) per angle) and\n"
      "optimised against the scene's edges with the generic model (optimise.* of the configuration); prints\n"
      "and writes OUT/table.md (error before and after per level and per input-error bin), OUT/trials.csv and\n"
      "OUT/optimisation.png (mean error after against before). --tree gives the exemplar scale of the\n"
      "pre-processing; no matching is run.");
  AddCommonOptions(optimisation, &o->common);
  optimisation->add_option("--levels", o->options.levels, "Noise levels k")->capture_default_str();
  optimisation->add_option("--trials", o->options.trials, "Perturbations per frame and level")->capture_default_str();
  optimisation->add_option("--step", o->options.frame_step, "Every N-th frame")->capture_default_str();
  optimisation->add_option("--seed", o->options.seed, "Seed of the perturbations")->capture_default_str();

  struct SelectArgs {
    CommonArgs common;
    SelectionExperimentOptions options;
    std::vector<std::string> selections = {"ours", "likelihood", "random", "none"};
  };
  auto sel = std::make_shared<SelectArgs>();
  sel->common.held_out = sel->options.held_out;
  CLI::App* selection = cmd->add_subcommand(
      "selection",
      "Frame selection from noisy ground truth on held-out scenes, like the reference's Table 5.4\n"
      "(docs/adaptation.md §7): per trial every frame's true full-body pose gets Gaussian noise, each method\n"
      "selects F frames from the noisy poses and the images (the generic model as the initial shape), and the\n"
      "mean pose vertex error of the chosen frames (generic model in the noisy pose against the subject's\n"
      "true shape in the true pose) is recorded; prints and writes OUT/table.md and OUT/trials.csv. No tree.");
  AddCommonOptions(selection, &sel->common, /*recognition=*/false);
  selection->add_option("--trials", sel->options.trials, "Trials (fresh noise each)")->capture_default_str();
  selection->add_option("--adapt-frames", sel->options.adapt_frames, "F, the frames to select")->capture_default_str();
  selection->add_option("--selections", sel->selections, "Selection methods (ours, likelihood, random, none)")
      ->capture_default_str();
  selection->add_option("--position-sigma", sel->options.position_sigma_m, "Noise of each root coordinate (m)")
      ->capture_default_str();
  selection->add_option("--angle-sigma", sel->options.angle_sigma_deg, "Noise of each joint angle (degrees)")
      ->capture_default_str();
  selection->add_option("--step", sel->options.frame_step, "Candidate frames: every N-th frame")->capture_default_str();
  selection->add_option("--seed", sel->options.seed, "Seed of the noise and the selection")->capture_default_str();

  auto load_model = [](const CommonArgs& c) {
    const sq::BodyShape shape = c.shape.empty() ? sq::BodyShape::Generic() : sq::ReadBodyShape(c.shape);
    RecognitionModel model = RecognitionModel::Load(c.tree, shape, /*allow_other_shape=*/!c.shape.empty());
    if (!model.match) Progress("the tree has no learned likelihoods: matching uses the chamfer fallback");
    return model;
  };
  auto thread_limit = [](int n) {
    std::unique_ptr<tbb::global_control> threads;
    if (n > 0)
      threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      static_cast<std::size_t>(n));
    return threads;
  };

  *run = [a, b, o, sel, tracking, adaptation, optimisation, selection, load_model, thread_limit]() {
    if (selection->parsed()) {
      const auto threads = thread_limit(sel->common.threads);
      SelectionExperimentOptions options = sel->options;
      options.out_dir = sel->common.out;
      options.held_out = HeldOut(sel->common);
      options.use_true_masks = sel->common.true_masks;
      options.methods.clear();
      for (const std::string& m : sel->selections) options.methods.push_back(adapt::ParseFrameSelectionMethod(m));
      std::string why;
      if (!options.IsValid(&why)) throw std::invalid_argument("experiment selection: " + why);
      const SelectionExperimentReport report =
          RunSelectionExperiment(options, [](const std::string& line) { Progress(line); });
      std::cout << report.ToMarkdown();
      std::cout << "written: " << (options.out_dir / "table.md").string() << " and trials.csv\n";
      return 0;
    }
    if (optimisation->parsed()) {
      const auto threads = thread_limit(o->common.threads);
      OptimisationExperimentOptions options = o->options;
      options.out_dir = o->common.out;
      options.held_out = HeldOut(o->common);
      options.config = LoadPipelineConfig(o->common.config, o->common.set);
      options.use_true_masks = o->common.true_masks;
      std::string why;
      if (!options.IsValid(&why)) throw std::invalid_argument("experiment optimisation: " + why);
      const RecognitionModel model = load_model(o->common);
      const OptimisationExperimentReport report =
          RunOptimisationExperiment(model, options, [](const std::string& line) { Progress(line); });
      std::cout << report.ToMarkdown();
      std::cout << "written: " << (options.out_dir / "table.md").string() << ", trials.csv and optimisation.png\n";
      return 0;
    }
    if (adaptation->parsed()) {
      const auto threads = thread_limit(b->common.threads);
      AdaptationExperimentOptions options = b->options;
      options.out_dir = b->common.out;
      options.held_out = HeldOut(b->common);
      options.generic_poses_dir = b->generic_poses;
      options.selections.clear();
      for (const std::string& m : b->selections) options.selections.push_back(adapt::ParseFrameSelectionMethod(m));
      options.optimizers.clear();
      for (const std::string& name : b->optimizers) options.optimizers.push_back(adapt::ParseShapeOptimizer(name));
      options.recover = !b->no_recover;
      options.recover_true_shape = !b->no_true_shape;
      options.config = LoadPipelineConfig(b->common.config, b->common.set);
      options.texture = !b->common.no_texture;
      options.use_true_masks = b->common.true_masks;
      std::string why;
      if (!options.IsValid(&why)) throw std::invalid_argument("experiment adaptation: " + why);
      const RecognitionModel model = load_model(b->common);
      const AdaptationExperimentReport report =
          RunAdaptationExperiment(model, options, [](const std::string& line) { Progress(line); });
      std::cout << report.ToMarkdown();
      std::cout << "written: " << (options.out_dir / "table.md").string()
                << " and per scene shape-*.json, poses-test-*.jsonl\n";
      return 0;
    }
    if (!tracking->parsed()) return 1;
    const auto threads = thread_limit(a->common.threads);
    TrackingExperimentOptions options = a->options;
    options.out_dir = a->common.out;
    options.held_out = HeldOut(a->common);
    options.config = LoadPipelineConfig(a->common.config, a->common.set);
    options.papf = !a->no_papf;
    options.texture = !a->common.no_texture;
    options.use_true_masks = a->common.true_masks;
    std::string why;
    if (!options.IsValid(&why)) throw std::invalid_argument("experiment tracking: " + why);
    const RecognitionModel model = load_model(a->common);
    const TrackingExperimentReport report =
        RunTrackingExperiment(model, options, [](const std::string& line) { Progress(line); });
    std::cout << report.ToMarkdown();
    std::cout << "written: " << (options.out_dir / "table.md").string() << " and per scene error.png, poses-*.jsonl\n";
    return 0;
  };
  return cmd;
}

}  // namespace mvpose::cli
