// `mvpose tree build|info|train`: the exemplar tree and its likelihoods.
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "mvpose/adapt/tree_adaptation.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/pipeline.h"
#include "mvpose/sq/body.h"
#include "mvpose/training.h"

namespace mvpose::cli {
namespace {

sq::BodyShape LoadShape(const std::string& path) {
  return path.empty() ? sq::BodyShape::Generic() : sq::ReadBodyShape(path);
}

void Train(RecognitionModel* model, const std::filesystem::path& tree_path, TreeTrainingOptions options) {
  TreeTrainingReport report;
  int last_percent = -1;
  std::string last_stage;
  const auto progress = [&](const std::string& stage, int done, int total) {
    if (stage != last_stage) {
      Progress(stage + " ...");
      last_stage = stage;
      last_percent = -1;
    }
    const int percent = total > 0 ? 100 * done / total : 100;
    if (percent != last_percent) ProgressBar(stage, done, total);
    last_percent = percent;
  };
  const exemplar::DensitySet set = TrainRecognitionModel(model, options, &report, progress);
  const auto out = RecognitionModel::LikelihoodsPathFor(tree_path);
  set.Write(out);
  std::cout << report.ToString() << "\nlikelihoods written to " << out.string() << "\n";
}

}  // namespace

CLI::App* AddTreeCommand(CLI::App& app, Runner* run) {
  CLI::App* cmd = app.add_subcommand(
      "tree", "Build, inspect or train an exemplar tree (method: exemplar.md; docs/exemplar.md)");
  cmd->require_subcommand(1);

  // build
  struct BuildArgs {
    std::string preset = "default";
    std::string out;
    std::string shape;
    int threads = 0;
    bool no_train = false;
    int train_scenes = TreeTrainingOptions{}.scenes;
    int train_frames = TreeTrainingOptions{}.frames_per_scene;
    std::string shared;
  };
  auto b = std::make_shared<BuildArgs>();
  CLI::App* build = cmd->add_subcommand(
      "build",
      "Build a tree for a body shape: enumerate the allowable poses of the preset, render\n"
      "their exemplars, cluster the top levels, assign every pose, cluster the sub-trees;\n"
      "then learn its likelihoods on its own synthetic training scenes (fixed seeds),\n"
      "written beside the tree as FILE.likelihoods.json.");
  build->add_option("--preset", b->preset, "tiny (~1e4 poses, tests), default (the demo), reference (Table A.1)")
      ->capture_default_str()
      ->check(CLI::IsMember({"tiny", "default", "reference"}));
  build->add_option("--out", b->out, "Tree file to write")->required();
  build->add_option("--shape", b->shape, "Body shape JSON (default: the generic model)")->check(CLI::ExistingFile);
  build->add_option("--threads", b->threads, "Worker threads (0 = all cores)")->capture_default_str();
  build->add_flag("--no-train", b->no_train, "Do not learn the likelihoods (matching falls back to chamfer thresholds)");
  build->add_option("--train-scenes", b->train_scenes, "Synthetic training scenes")->capture_default_str();
  build->add_option("--train-frames", b->train_frames, "Frames per training scene")->capture_default_str();
  build->add_option("--shared", b->shared,
                    "Folder with data/mocap/*.bvh for training motions (default: $MVPOSE_SHARED_DIR)");

  // info
  auto info_path = std::make_shared<std::string>();
  CLI::App* info = cmd->add_subcommand("info", "Print a tree's levels, sizes, pose counts, memory and build parameters");
  info->add_option("file", *info_path, "Tree file")->required()->check(CLI::ExistingFile);

  // train
  struct TrainArgs {
    std::string file;
    std::vector<std::string> data;
    std::string shape;
    std::string shared;
    int train_scenes = TreeTrainingOptions{}.scenes;
    int train_frames = TreeTrainingOptions{}.frames_per_scene;
    int threads = 0;
    bool true_masks = false;
    int render_targets = TreeTrainingOptions{}.render_target_per_frame;
    bool render_optimised = TreeTrainingOptions{}.render_optimised;
  };
  auto t = std::make_shared<TrainArgs>();
  CLI::App* train = cmd->add_subcommand(
      "train",
      "Re-learn a tree's likelihoods, from given scenes with ground truth (never the scene you test on) or, without\n"
      "--data, from the synthetic training scenes `tree build` uses (fixed seeds)");
  train->add_option("file", t->file, "Tree file")->required()->check(CLI::ExistingFile);
  train->add_option("--data", t->data, "Dataset folders with groundtruth.jsonl (default: synthetic training scenes)")
      ->check(CLI::ExistingDirectory);
  train->add_option("--train-scenes", t->train_scenes, "Without --data: synthetic training scenes")->capture_default_str();
  train->add_option("--train-frames", t->train_frames, "Without --data: frames per training scene")->capture_default_str();
  train->add_option("--shared", t->shared,
                    "Without --data: folder with data/mocap/*.bvh for training motions (default: $MVPOSE_SHARED_DIR)");
  train->add_option("--threads", t->threads, "Worker threads (0 = all cores)")->capture_default_str();
  train->add_option("--shape", t->shape, "Body shape the tree was built for (default: generic)")->check(CLI::ExistingFile);
  train->add_flag("--true-masks", t->true_masks, "Use the datasets' foreground masks instead of background subtraction");
  train->add_option("--render-targets", t->render_targets,
                    "Rendering classes: correct cascade hypotheses per frame used as targets besides the truth")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  train->add_flag("--render-optimised", t->render_optimised,
                  "Rendering classes: also score every target and non-target after local optimisation, labelled "
                  "again by its distance to the truth (docs/local-optimisation.md)");

  // adapt
  struct AdaptArgs {
    std::string file, shape, out;
    int warp_level = 0;
    int check = adapt::TreeAdaptationOptions{}.check_nodes;
    int threads = 0;
    bool rerender = false;
  };
  auto a = std::make_shared<AdaptArgs>();
  CLI::App* adapt_cmd = cmd->add_subcommand(
      "adapt",
      "Adapt a tree to another body shape without rebuilding it (docs/adaptation.md): the upper levels\n"
      "are re-rendered with the shape, each node of the warp level is matched to its re-rendering by\n"
      "shape contexts and a thin-plate spline, and the warp moves all exemplars below it. The\n"
      "likelihoods of FILE are copied beside OUT. Prints the chamfer error of a sample of warped\n"
      "exemplars against re-rendered ones, next to that of the unadapted exemplars.");
  adapt_cmd->add_option("file", a->file, "Tree file (usually built for the generic model)")
      ->required()
      ->check(CLI::ExistingFile);
  adapt_cmd->add_option("--shape", a->shape, "Body shape JSON, e.g. from `mvpose adapt`")
      ->required()
      ->check(CLI::ExistingFile);
  adapt_cmd->add_option("--out", a->out, "Adapted tree file")->required();
  adapt_cmd->add_option("--warp-level", a->warp_level,
                        "Level whose nodes get one warp each (0 = the level above the leaves)")
      ->capture_default_str();
  adapt_cmd->add_option("--check", a->check,
                        "Exemplars below the warp level re-rendered to measure the error (0 = none)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  adapt_cmd->add_flag("--rerender", a->rerender,
                      "Re-render every exemplar with the shape instead of warping (exact, the clustering kept; "
                      "about as fast here)");
  adapt_cmd->add_option("--threads", a->threads, "Worker threads (0 = all cores)")->capture_default_str();

  *run = [cmd, build, info, train, b, info_path, t, adapt_cmd, a]() {
    if (adapt_cmd->parsed()) {
      exemplar::ExemplarTree::OpenOptions open;
      open.allow_other_shape = true;
      const exemplar::ExemplarTree tree = exemplar::ExemplarTree::Open(a->file, open);
      const sq::BodyShape shape = sq::ReadBodyShape(a->shape);
      adapt::TreeAdaptationOptions options;
      options.warp_level = a->warp_level;
      options.check_nodes = a->check;
      options.threads = a->threads;
      if (a->rerender) options.method = adapt::TreeAdaptationOptions::Method::kRerender;
      adapt::TreeAdaptationReport report;
      std::string last;
      const exemplar::TreeData data = adapt::AdaptTree(tree, shape, options, &report,
                                                       [&](const std::string& stage, int done, int total) {
                                                         if (stage != last) Progress(stage + " ...");
                                                         last = stage;
                                                         ProgressBar(stage, done, total);
                                                       });
      exemplar::ExemplarTree::Write(a->out, data);
      std::cout << report.ToString() << "\nadapted tree written to " << a->out << "\n";
      const std::filesystem::path lik = RecognitionModel::LikelihoodsPathFor(a->file);
      if (std::filesystem::exists(lik)) {
        const std::filesystem::path out_lik = RecognitionModel::LikelihoodsPathFor(a->out);
        exemplar::DensitySet::Read(lik).Write(out_lik);  // validated, written atomically
        std::cout << "likelihoods copied to " << out_lik
                  << " (learned with the original shape; `mvpose tree train` re-learns them)\n";
      } else {
        std::cout << "no likelihoods beside " << a->file << " (run `mvpose tree train` on the adapted tree)\n";
      }
      return 0;
    }
    if (build->parsed()) {
      const sq::BodyShape shape = LoadShape(b->shape);
      exemplar::TreeBuildOptions options = exemplar::TreeBuildOptions::Preset(b->preset);
      options.threads = b->threads;
      Progress("building the " + b->preset + " tree ...");
      std::string last;
      exemplar::TreeBuildReport report;
      exemplar::TreeData data = exemplar::BuildTree(shape, options, &report,
                                                    [&](const std::string& stage, std::int64_t done, std::int64_t total) {
                                                      if (stage != last) {
                                                        Progress(stage + " ...");
                                                        last = stage;
                                                      }
                                                      ProgressBar(stage, static_cast<int>(std::min<std::int64_t>(done, 1 << 30)),
                                                                  static_cast<int>(std::min<std::int64_t>(total, 1 << 30)));
                                                    });
      exemplar::ExemplarTree::Write(b->out, data);
      std::cout << report.ToString() << "\ntree written to " << b->out << "\n";
      if (!b->no_train) {
        RecognitionModel model = RecognitionModel::Load(b->out, shape);
        TreeTrainingOptions to;
        to.scenes = b->train_scenes;
        to.frames_per_scene = b->train_frames;
        to.shared_dir = b->shared.empty() ? DefaultSharedDir() : std::filesystem::path(b->shared);
        to.threads = b->threads;
        Train(&model, b->out, to);
      }
      return 0;
    }
    if (info->parsed()) {
      exemplar::ExemplarTree::OpenOptions open;
      open.allow_other_shape = true;
      const exemplar::ExemplarTree tree = exemplar::ExemplarTree::Open(*info_path, open);
      std::cout << "tree " << *info_path << ": " << tree.file_bytes() / (1024.0 * 1024.0) << " MiB, "
                << tree.num_poses() << " poses, shape hash " << std::hex << tree.shape_hash() << std::dec
                << (tree.shape_hash() == exemplar::ShapeHash(sq::BodyShape::Generic()) ? " (generic model)" : "")
                << "\n";
      for (int l = 1; l <= tree.num_levels(); ++l) {
        const auto level = tree.level(l);
        std::int64_t points = 0, poses = 0;
        for (const auto& n : level) points += n.num_points, poses += n.num_poses;
        std::cout << "  level " << l << ": " << level.size() << " nodes, " << (level.empty() ? 0 : points / static_cast<std::int64_t>(level.size()))
                  << " edge points per node";
        if (l == tree.num_levels()) std::cout << ", " << static_cast<double>(poses) / std::max<std::size_t>(1, level.size()) << " poses per leaf";
        std::cout << "\n";
      }
      std::cout << "build parameters: " << tree.build_parameters_json() << "\n";
      const auto lik = RecognitionModel::LikelihoodsPathFor(*info_path);
      std::cout << "likelihoods: " << (std::filesystem::exists(lik) ? lik.string() : "none (run `mvpose tree train`)") << "\n";
      return 0;
    }
    if (train->parsed()) {
      const sq::BodyShape shape = LoadShape(t->shape);
      RecognitionModel model = RecognitionModel::Load(t->file, shape);
      TreeTrainingOptions to;
      for (const auto& d : t->data) to.datasets.emplace_back(d);
      to.scenes = t->train_scenes;
      to.frames_per_scene = t->train_frames;
      to.shared_dir = t->shared.empty() ? DefaultSharedDir() : std::filesystem::path(t->shared);
      to.threads = t->threads;
      to.use_true_masks = t->true_masks;
      to.render_target_per_frame = t->render_targets;
      to.render_optimised = t->render_optimised;
      Train(&model, t->file, to);
      return 0;
    }
    (void)cmd;
    return 1;
  };
  return cmd;
}

}  // namespace mvpose::cli
