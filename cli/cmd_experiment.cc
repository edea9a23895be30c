// `mvpose experiment tracking`: the Table 4.1-style comparison of
// detections only, detections + predictions and the PAPF on held-out scenes.
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <tbb/global_control.h>

#include "commands.h"
#include "mvpose/experiment.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/pipeline.h"
#include "mvpose/sq/body.h"

namespace mvpose::cli {

CLI::App* AddExperimentCommand(CLI::App& app, Runner* run) {
  struct Args {
    std::string tree;
    std::string out;
    std::string shape;
    std::string shared;
    std::string config;
    std::vector<std::string> set;
    std::vector<std::string> data;
    TrackingExperimentOptions options;
    bool no_papf = false;
    bool no_texture = false;
    int threads = 0;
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
      "error.png (error over time), and OUT/table.md (per scene and pooled mean (std) in cm).");
  cmd->require_subcommand(1);
  tracking->add_option("--tree", a->tree, "Exemplar tree with its likelihoods (`mvpose tree build`)")
      ->required()
      ->check(CLI::ExistingFile);
  tracking->add_option("--out", a->out, "Output folder")->required();
  tracking->add_option("--data", a->data, "Held-out datasets with ground truth instead of generated scenes")
      ->check(CLI::ExistingDirectory);
  tracking->add_option("--scenes", a->options.scenes, "Generated scenes")->capture_default_str();
  tracking->add_option("--frames", a->options.frames, "Frames per generated scene")->capture_default_str();
  tracking->add_option("--first-seed", a->options.first_seed,
                       "Seed of the first generated scene (keep away from the tree's training seeds 70001..)")
      ->capture_default_str();
  tracking->add_option("--clutter", a->options.clutter, "Clutter level of generated scenes (0..3)")
      ->capture_default_str();
  tracking->add_option("--cameras", a->options.cameras, "Camera rig of generated scenes ('reference' or 'ring:N')")
      ->capture_default_str();
  tracking->add_option("--shared", a->shared, "Folder with data/mocap/*.bvh (default: $MVPOSE_SHARED_DIR)");
  tracking->add_option("--particles", a->options.papf_particles, "PAPF particles per layer")->capture_default_str();
  tracking->add_flag("--no-papf", a->no_papf, "Leave out the PAPF baseline");
  tracking->add_flag("--no-texture", a->no_texture, "Shape cue only (as `mvpose run --no-texture`)");
  tracking->add_flag("--true-masks", a->options.use_true_masks,
                     "Use the datasets' true foreground masks instead of background subtraction (diagnostics)");
  tracking->add_option("--shape", a->shape, "Body shape JSON of the recogniser (default: the generic model)")
      ->check(CLI::ExistingFile);
  tracking->add_option("--config", a->config, "Configuration JSON ({\"key\": value, ...})")->check(CLI::ExistingFile);
  tracking->add_option("--set", a->set, "Override one configuration value, key=value (repeatable)");
  tracking->add_option("--threads", a->threads, "Worker threads (0 = all cores)")->capture_default_str();

  *run = [a, tracking]() {
    if (!tracking->parsed()) return 1;
    std::unique_ptr<tbb::global_control> threads;
    if (a->threads > 0)
      threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      static_cast<std::size_t>(a->threads));
    TrackingExperimentOptions options = a->options;
    options.out_dir = a->out;
    for (const std::string& d : a->data) options.datasets.emplace_back(d);
    options.shared_dir = a->shared.empty() ? DefaultSharedDir() : std::filesystem::path(a->shared);
    options.config = LoadPipelineConfig(a->config, a->set);
    options.papf = !a->no_papf;
    options.texture = !a->no_texture;
    options.threads = a->threads;
    std::string why;
    if (!options.IsValid(&why)) throw std::invalid_argument("experiment tracking: " + why);
    const sq::BodyShape shape = a->shape.empty() ? sq::BodyShape::Generic() : sq::ReadBodyShape(a->shape);
    const RecognitionModel model = RecognitionModel::Load(a->tree, shape, /*allow_other_shape=*/!a->shape.empty());
    if (!model.match) Progress("the tree has no learned likelihoods: matching uses the chamfer fallback");
    const TrackingExperimentReport report =
        RunTrackingExperiment(model, options, [](const std::string& line) { Progress(line); });
    std::cout << report.ToMarkdown();
    std::cout << "written: " << (options.out_dir / "table.md").string() << " and per scene error.png, poses-*.jsonl\n";
    return 0;
  };
  return cmd;
}

}  // namespace mvpose::cli
