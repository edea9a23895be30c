// `mvpose adapt`: adapt the body shape to the person of a dataset from the
// poses of a recovery run (frame selection + batch shape/pose fit).
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <tbb/global_control.h>

#include "commands.h"
#include "mvpose/adaptation.h"
#include "mvpose/dataset.h"
#include "mvpose/records.h"
#include "mvpose/sq/body.h"

namespace mvpose::cli {
namespace {

std::string Fixed(double x, int digits) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(digits);
  s << x;
  return s.str();
}

}  // namespace

CLI::App* AddAdaptCommand(CLI::App& app, Runner* run) {
  struct Args {
    std::string dataset;
    std::string poses;
    std::string out;
    std::string initial;
    int frames = 8;
    std::string selection = "ours";
    std::string optimizer = "smd";
    int person = -1;
    unsigned seed = 1;
    int max_candidates = 0;
    bool true_masks = false;
    bool select_only = false;
    bool twins = false;
    std::string overlay;
    int overlay_height = 360;
    double penalty_weight = adapt::ShapeAdaptationOptions{}.mu_penalty;
    int iterations = adapt::ShapeAdaptationOptions{}.max_iterations;
    double outline_weight = adapt::ShapeObjectiveOptions{}.outline_weight;
    int threads = 0;
  };
  auto a = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "adapt",
      "Adapt the body model to the person of DATASET (method/adapt.md B): from the poses of a\n"
      "recovery run (POSES.jsonl, e.g. `mvpose run` output or the ground truth), select F frames\n"
      "that fit well and show the body from different sides, then fit the 63 shape and F x 25\n"
      "pose parameters to the scene edges (and colour) of those frames. Writes the shape to\n"
      "SHAPE.json (use it with `mvpose run --shape`). With a synthetic dataset the model vertex\n"
      "error to the subject's true shape is printed before and after.");
  cmd->add_option("dataset", a->dataset, "Dataset folder (docs/datasets.md)")->required();
  cmd->add_option("--poses", a->poses, "Poses of the person per frame (poses.jsonl / groundtruth.jsonl)")
      ->required();
  cmd->add_option("--out", a->out, "Output body shape JSON")->required();
  cmd->add_option("--initial-shape", a->initial, "Initial body shape JSON (default: the generic model)");
  cmd->add_option("--frames", a->frames, "Number of frames F to select")->capture_default_str()->check(
      CLI::PositiveNumber);
  cmd->add_option("--selection", a->selection,
                  "Frame selection: ours (annealing on fit + coverage), likelihood (best fit), random, "
                  "none (all frames)")
      ->capture_default_str()
      ->check(CLI::IsMember({"ours", "likelihood", "random", "none"}));
  cmd->add_option("--optimizer", a->optimizer,
                  "smd (stochastic meta-descent), lbfgs or simplex (Nelder-Mead on a silhouette cost)")
      ->capture_default_str()
      ->check(CLI::IsMember({"smd", "lbfgs", "simplex"}));
  cmd->add_option("--person", a->person, "Person id in POSES (default: the only one)");
  cmd->add_option("--seed", a->seed, "Seed of the frame selection and the optimiser")->capture_default_str();
  cmd->add_option("--max-candidates", a->max_candidates,
                  "Consider at most this many frames (evenly spread; 0 = all)")
      ->capture_default_str();
  cmd->add_flag("--true-masks", a->true_masks, "Use the dataset's true foreground masks (diagnostics)");
  cmd->add_flag("--select-only", a->select_only, "Only select the frames; write the initial shape");
  cmd->add_flag("--twins", a->twins,
                "Front/back test: fit also to the selected poses turned front to back (arms exchanged) and keep "
                "the better fit (docs/adaptation.md §4)");
  cmd->add_option("--overlay", a->overlay,
                  "Write DIR/frame_<F>.png per selected frame: every view cut to the person, with the model "
                  "before (grey) and after (magenta) the fit, and the ground truth (green) when the dataset "
                  "has it");
  cmd->add_option("--overlay-height", a->overlay_height, "Height of each view in the overlays (pixels)")
      ->capture_default_str()
      ->check(CLI::Range(64, 4000));
  cmd->add_option("--penalty-weight", a->penalty_weight,
                  "mu of (S1b): the weight of the penalties E_p (the anthropometric prior on the shape and the "
                  "joint limits on the poses)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--outline-weight", a->outline_weight,
                  "Weight of E_o, the reverse contour term (an extension; 0 = off, the method): the distance from "
                  "the person's silhouette outline to the model's rim (docs/adaptation.md §4)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--iterations", a->iterations,
                  "niterGlobal: the optimiser's iterations over all levels of D_vertex (smd; the evaluation budget "
                  "of lbfgs)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->add_option("--threads", a->threads, "Worker threads (0 = all cores)")->capture_default_str();

  *run = [a]() {
    namespace fs = std::filesystem;
    if (!fs::is_directory(a->dataset))
      throw std::runtime_error("adapt: dataset folder " + a->dataset + " does not exist");
    if (!fs::is_regular_file(a->poses))
      throw std::runtime_error("adapt: poses file " + a->poses + " does not exist");
    if (!a->initial.empty() && !fs::is_regular_file(a->initial))
      throw std::runtime_error("adapt: initial shape file " + a->initial + " does not exist");
    std::unique_ptr<tbb::global_control> threads;
    if (a->threads > 0)
      threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      static_cast<std::size_t>(a->threads));

    const Dataset dataset = Dataset::Open(a->dataset);
    const std::vector<FrameRecord> poses = ReadFrameRecords(a->poses);
    AdaptOptions options;
    if (!a->initial.empty()) options.initial_shape = sq::ReadBodyShape(a->initial);
    options.person_id = a->person;
    options.max_candidate_frames = a->max_candidates;
    options.frames.use_true_masks = a->true_masks;
    options.selection.method = adapt::ParseFrameSelectionMethod(a->selection);
    options.selection.num_frames = a->frames;
    options.selection.seed = a->seed;
    options.select_only = a->select_only;
    options.twins = a->twins;
    options.poses_source = a->poses;
    options.shape.seed = a->seed;
    options.shape.optimizer = adapt::ParseShapeOptimizer(a->optimizer);
    options.shape.mu_penalty = a->penalty_weight;
    options.shape.max_iterations = a->iterations;
    options.shape.objective.outline_weight = a->outline_weight;
    Progress(dataset.Summary());
    const AdaptResult r = AdaptDatasetShape(dataset, poses, options, [](const std::string& stage, int done, int total) {
      ProgressBar(stage, done, total);
    });
    sq::WriteBodyShape(a->out, r.shape);

    std::cout << "person " << r.person_id << ": " << r.candidate_frames.size() << " candidate frames";
    if (r.upper_body_only > 0) std::cout << " (" << r.upper_body_only << " selected with standing legs)";
    std::cout << "\nselected (" << a->selection << "):";
    for (int f : r.selected_frames) std::cout << " " << f;
    std::cout << "\nselection: E_sel " << Fixed(r.selection.e_sel, 3) << "  E_ccd " << Fixed(r.selection.e_ccd, 3)
              << "  mean E_s " << Fixed(r.selection.mean_e_s, 3) << "\n";
    if (r.adapted) {
      std::cout << "objective: " << Fixed(r.objective_before, 4) << " -> " << Fixed(r.objective_after, 4) << " ("
                << r.iterations << " iterations, " << a->optimizer << ")\n";
      if (r.other_objective_after) {
        std::cout << "front/back test: "
                  << (r.turned ? "the poses turned front to back fit better" : "the poses as given fit better")
                  << " (the other fit's objective " << Fixed(*r.other_objective_after, 4) << ")\n";
      }
    }
    if (r.vertex_error_before_cm && r.adapted) {
      std::cout << "model vertex error to the subject's shape: " << Fixed(*r.vertex_error_before_cm, 2) << " -> "
                << Fixed(*r.vertex_error_after_cm, 2) << " cm\n";
    }
    else if (r.vertex_error_before_cm) {
      std::cout << "model vertex error to the subject's shape: " << Fixed(*r.vertex_error_before_cm, 2) << " cm\n";
    }
    std::vector<std::pair<std::string, sq::BodyShape>> shapes = {{"initial", r.initial_shape}};
    if (r.adapted) shapes.emplace_back("adapted", r.shape);
    if (const std::optional<sq::BodyShape> truth = SubjectShapeOfPerson(dataset, r.person_id))
      shapes.emplace_back("subject (ground truth)", *truth);
    std::cout << BodyDimensionsTable(shapes);
    std::cout << "time: observations " << Fixed(r.frames_seconds, 1) << " s, selection "
              << Fixed(r.selection_seconds, 2) << " s (contours and lattice transforms "
              << Fixed(r.selection.precompute_seconds, 2) << " s, search " << Fixed(r.selection.search_seconds, 3)
              << " s), adaptation " << Fixed(r.adaptation_seconds, 1) << " s\n";
    Progress("wrote " + a->out);
    if (!a->overlay.empty()) {
      const std::vector<fs::path> files = WriteAdaptationOverlays(dataset, r, a->overlay, a->overlay_height);
      Progress("wrote " + std::to_string(files.size()) + " overlays to " + a->overlay);
    }
    return 0;
  };
  return cmd;
}

}  // namespace mvpose::cli
