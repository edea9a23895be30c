// `mvpose run`: recover the poses of a dataset.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <tbb/global_control.h>

#include "commands.h"
#include "mvpose/adaptation.h"
#include "mvpose/dataset.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/papf.h"
#include "mvpose/pipeline.h"
#include "mvpose/sq/body.h"

namespace mvpose::cli {

CLI::App* AddRunCommand(CLI::App& app, Runner* run) {
  struct Args {
    std::string dataset;
    std::string tree;
    std::string out;
    std::string mode = "track";
    std::string tracker = "viterbi";
    int papf_particles = 200;
    bool no_predictions = false;
    bool immediate = false;
    std::string detections_only_out;
    bool no_texture = false;
    int delay = -1;
    std::string config;
    std::vector<std::string> set;
    std::string shape;
    bool keep_tree = false;
    int threads = 0;
    bool timing = false;
    int candidates = 0;
    int first = -1;
    int frames = -1;
    bool true_masks = false;
    bool print_config = false;
    std::string masks_out;
    std::vector<int> stage_k;
    OnlineAdaptationOptions online;
  };
  auto a = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "run",
      "Recover the 3D poses of every frame of DATASET: pre-processing, exemplar matching and\n"
      "pose selection in every view, exemplar-based verification across views, rendering-based\n"
      "verification, local optimisation of the best hypotheses, and (--mode track, the default)\n"
      "temporal integration of the hypotheses and of predictions from the best trajectories\n"
      "(List Viterbi). Writes one line per frame and person to POSES.jsonl (docs/datasets.md);\n"
      "`mvpose eval` compares it with ground truth.");
  cmd->add_option("dataset", a->dataset, "Dataset folder (docs/datasets.md)")->check(CLI::ExistingDirectory);
  cmd->add_option("--tree", a->tree, "Exemplar tree (`mvpose tree build`); its likelihoods are read from FILE.likelihoods.json")
      ->check(CLI::ExistingFile);
  cmd->add_option("--out", a->out, "Output poses.jsonl");
  cmd->add_option("--mode", a->mode,
                  "track: trajectories over frames (docs/tracking.md); single: every frame on its own")
      ->capture_default_str()
      ->check(CLI::IsMember({"single", "track"}));
  cmd->add_option("--tracker", a->tracker,
                  "track: viterbi (the cascade's hypotheses + predictions, List Viterbi) or papf (the partitioned "
                  "annealed particle filter baseline on the same likelihood, started from the ground truth of the "
                  "first frame when the dataset has it)")
      ->capture_default_str()
      ->check(CLI::IsMember({"viterbi", "papf"}));
  cmd->add_option("--particles", a->papf_particles, "papf: particles per layer")->capture_default_str();
  cmd->add_flag("--no-predictions", a->no_predictions, "track: detections only, no predicted states");
  cmd->add_option("--delay", a->delay,
                  "track: frames of delay of the final decision (default: the configuration's tracker.delay)");
  cmd->add_option("--detections-only-out", a->detections_only_out,
                  "track: also write the decoding of the detections alone (no predictions) of the same run to "
                  "this poses.jsonl (the baseline of docs/tracking.md at little extra cost)");
  cmd->add_flag("--no-texture", a->no_texture,
                "Shape cue only: no texture cue in the rendering verifier (it is used when the tree's likelihoods "
                "hold texture classes)");
  cmd->add_flag("--immediate", a->immediate,
                "track: write the rank-1 trajectory's current state instead of the delayed decision");
  cmd->add_option("--config", a->config, "Configuration JSON ({\"key\": value, ...})")->check(CLI::ExistingFile);
  cmd->add_option("--set", a->set, "Override one configuration value, key=value (repeatable)");
  cmd->add_option("--shape", a->shape,
                  "Body shape JSON, e.g. from `mvpose adapt` (default: the generic model); a tree built for another "
                  "shape is adapted to it first by re-rendering its exemplars (exact; seconds for the default tree)")
      ->check(CLI::ExistingFile);
  cmd->add_flag("--keep-tree", a->keep_tree,
                "With --shape: use a tree built for another shape as it is (no re-rendering)");
  cmd->add_option("--threads", a->threads, "Worker threads (0 = all cores)")->capture_default_str();
  cmd->add_flag("--timing", a->timing, "Print the per-stage time per frame (like Table 6.1)");
  cmd->add_option("--candidates", a->candidates, "Also write the next K ranked hypotheses")->capture_default_str();
  cmd->add_option("--first-frame", a->first, "First frame (default: the dataset's)");
  cmd->add_option("--frames", a->frames, "Number of frames (default: all)");
  cmd->add_flag("--true-masks", a->true_masks, "Use the dataset's true foreground masks (diagnostics)");
  cmd->add_option("--masks-out", a->masks_out,
                  "Diagnostics: write DIR/frame_<F>.png per frame, the views with the foreground of background "
                  "subtraction (red) and the person blobs' masks and ROIs (green)");
  cmd->add_option("--stage-report", a->stage_k,
                  "With ground truth: print the error of the best among the top K after each stage, for these K "
                  "(e.g. --stage-report 1 10 50)");
  cmd->add_flag("--online-adapt", a->online.enabled,
                "Adapt the body shape while running (docs/adaptation.md §7): every --online-every frames from "
                "frame --online-start on, select F frames among those recovered so far and, when the selection "
                "changed, fit the shape to them and go on with the tree re-rendered for it (one person)");
  cmd->add_option("--online-start", a->online.start, "On-line adaptation: first check after this many frames")
      ->capture_default_str();
  cmd->add_option("--online-every", a->online.every, "On-line adaptation: frames between checks")
      ->capture_default_str();
  cmd->add_option("--online-frames", a->online.frames, "On-line adaptation: F, the frames to select")
      ->capture_default_str();
  cmd->add_flag("--online-twins", a->online.twins,
                "On-line adaptation: the front/back test of `mvpose adapt --twins` at each fit");
  cmd->add_option("--online-shape-out", a->online.shape_out,
                  "On-line adaptation: write the shape in use at the end to this JSON file");
  cmd->add_flag("--print-config", a->print_config, "Print the configuration (every key with its value) and exit");
  *run = [a]() {
    PipelineConfig config = LoadPipelineConfig(a->config, a->set);
    if (a->delay >= 0) config.tracker.delay = a->delay;
    if (a->print_config) {
      std::cout << config.ToJson() << "\n";
      return 0;
    }
    if (a->dataset.empty() || a->tree.empty() || a->out.empty())
      throw std::invalid_argument("run: DATASET, --tree FILE and --out POSES.jsonl are required");
    std::unique_ptr<tbb::global_control> threads;
    if (a->threads > 0)
      threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      static_cast<std::size_t>(a->threads));
    const sq::BodyShape shape = a->shape.empty() ? sq::BodyShape::Generic() : sq::ReadBodyShape(a->shape);
    const Dataset dataset = Dataset::Open(a->dataset);
    RecognitionModel model = RecognitionModel::Load(a->tree, shape, /*allow_other_shape=*/!a->shape.empty());
    if (!a->shape.empty() && model.tree->shape_hash() != exemplar::ShapeHash(shape)) {
      if (a->keep_tree) {
        Progress("the tree was built for another body shape: its exemplars are not adapted to " + a->shape);
      } else {
        adapt::TreeAdaptationOptions tree_options;
        tree_options.method = adapt::TreeAdaptationOptions::Method::kRerender;
        tree_options.check_nodes = 0;
        tree_options.threads = a->threads;
        adapt::TreeAdaptationReport report;
        model = AdaptRecognitionModel(model, shape, tree_options, &report,
                                      [](const std::string& stage, int done, int total) {
                                        ProgressBar(stage, done, total);
                                      });
        char secs[32];
        std::snprintf(secs, sizeof secs, "%.1f", report.seconds);
        Progress("the tree was built for another body shape: its " + std::to_string(report.rerendered) +
                 " exemplars re-rendered for " + a->shape + " in " + secs + " s (likelihoods kept)");
      }
    }
    Progress(model.Describe());
    if (a->tracker == "papf") {
      if (a->mode != "track") throw std::invalid_argument("run: --tracker papf needs --mode track");
      if (a->online.enabled) throw std::invalid_argument("run: --online-adapt works with the viterbi tracker only");
      PapfRunOptions po;
      po.out = a->out;
      po.config = config;
      po.first_frame = a->first;
      po.num_frames = a->frames;
      po.use_true_masks = a->true_masks;
      po.papf.particles = a->papf_particles;
      const PapfRunResult r =
          RunPapf(dataset, model, po, [](int done, int total) { ProgressBar("frames", done, total); });
      Progress("wrote " + a->out + " (PAPF started at frame " + std::to_string(r.init_frame) + " from " +
               r.init_source + ")");
      if (a->timing) std::cout << r.summary.seconds.ToTable(r.summary.frames);
      return 0;
    }
    RunOptions options;
    options.out = a->out;
    options.config = config;
    options.mode = RunModeFromName(a->mode);
    options.predictions = !a->no_predictions;
    options.delayed_output = !a->immediate;
    options.detections_only_out = a->detections_only_out;
    options.texture = !a->no_texture;
    options.candidates = a->candidates;
    options.first_frame = a->first;
    options.num_frames = a->frames;
    options.use_true_masks = a->true_masks;
    options.masks_out = a->masks_out;
    options.stage_report_k = a->stage_k;
    options.online_adaptation = a->online;
    if (!a->online.enabled && !a->online.shape_out.empty())
      throw std::invalid_argument("run: --online-shape-out needs --online-adapt");
    const RunSummary summary =
        RunDataset(dataset, model, options, [](int done, int total) { ProgressBar("frames", done, total); });
    Progress("wrote " + a->out + " (" + std::to_string(summary.people_records) + " person records in " +
             std::to_string(summary.frames) + " frames)");
    if (summary.frames_without_person > 0) {
      Progress(std::to_string(summary.frames_without_person) + " frame(s) without a person blob, e.g.:");
      for (const std::string& n : summary.notes) Progress("  " + n);
    }
    if (a->timing) {
      std::cout << summary.seconds.ToTable(summary.frames);
      if (model.leaf_dts) {
        const exemplar::LeafDistanceTransforms& dts = *model.leaf_dts;
        char buf[256];
        const std::string bound =
            dts.max_bytes() > 0 ? std::to_string(dts.max_bytes() / 1048576) + " MiB" : std::string("none");
        std::snprintf(buf, sizeof buf,
                      "leaf DT cache: %lld DTs built (%lld dropped) for %lld leaves; holds %.0f MiB, at most %.0f MiB; "
                      "bound %s (memory.leaf_dt_cache_mib)\n",
                      static_cast<long long>(dts.built()), static_cast<long long>(dts.dropped()),
                      static_cast<long long>(dts.num_leaves()), dts.bytes() / 1048576.0, dts.peak_bytes() / 1048576.0,
                      bound.c_str());
        std::cout << buf;
      }
    }
    if (!a->stage_k.empty()) std::cout << summary.stages.ToTable();
    if (!summary.adaptations.empty()) std::cout << OnlineAdaptationTable(summary.adaptations);
    if (!a->online.shape_out.empty()) Progress("wrote the adapted shape to " + a->online.shape_out.string());
    return 0;
  };
  return cmd;
}

}  // namespace mvpose::cli
