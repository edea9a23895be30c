#include "mvpose/adaptation_experiment.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

#include "mvpose/adaptation.h"
#include "mvpose/atomic_file.h"
#include "mvpose/dataset.h"
#include "mvpose/records.h"
#include "mvpose/sq/metrics.h"
#include "experiment_text.h"

namespace mvpose {
namespace {

using experiment_text::Cell;
using experiment_text::Fixed;
using experiment_text::SecondsSince;


// The records of frames [lo, hi).
std::vector<FrameRecord> FramesIn(const std::vector<FrameRecord>& records, int lo, int hi) {
  std::vector<FrameRecord> out;
  for (const FrameRecord& r : records)
    if (r.frame >= lo && r.frame < hi) out.push_back(r);
  return out;
}

std::vector<FrameRecord> FramesOf(const std::vector<FrameRecord>& records, const std::vector<int>& frames) {
  std::vector<FrameRecord> out;
  for (const FrameRecord& r : records)
    if (std::find(frames.begin(), frames.end(), r.frame) != frames.end()) out.push_back(r);
  return out;
}

std::string FileLabel(const std::string& label) {
  std::string s;
  for (char c : label) s += (std::isalnum(static_cast<unsigned char>(c)) || c == '-') ? c : '_';
  return s;
}

// The label of a shape's selection method without its repetition.
std::string MethodLabel(const AdaptationExperimentShape& s) {
  std::string label(adapt::Name(s.selection));
  if (s.label.find('+') != std::string::npos) label += " + " + std::string(adapt::Name(s.optimizer));
  return label;
}

}  // namespace

bool AdaptationExperimentOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (out_dir.empty()) return fail("out_dir is empty");
  if (!held_out.IsValid(why)) return false;
  if (!(train_fraction > 0 && train_fraction < 1)) return fail("train_fraction must be in (0, 1)");
  if (adapt_frames < 1) return fail("adapt_frames must be >= 1");
  if (selections.empty()) return fail("no selection method");
  if (optimizers.empty()) return fail("no optimiser");
  if (random_repetitions < 1) return fail("random_repetitions must be >= 1");
  if (online && !online_options.IsValid(why)) return false;
  if (max_candidate_frames < 0) return fail("max_candidate_frames must be >= 0");
  if (!(std::isfinite(outline_weight) && outline_weight >= 0)) return fail("outline_weight must be >= 0");
  return true;
}

AdaptationExperimentReport RunAdaptationExperiment(const RecognitionModel& generic,
                                                   const AdaptationExperimentOptions& options,
                                                   const std::function<void(const std::string&)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("adaptation experiment: " + why);
  auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  namespace fs = std::filesystem;
  fs::create_directories(options.out_dir);
  AdaptationExperimentReport report;
  const std::vector<HeldOutScene> scenes = PrepareHeldOutScenes(options.held_out, options.out_dir / "scenes", say);

  for (std::size_t i = 0; i < scenes.size(); ++i) {
    const HeldOutScene& held = scenes[i];
    const Dataset dataset = OpenHeldOutScene(held);
    const sq::BodyShape subject = RequireSubjectShape(dataset, 0);
    const std::vector<FrameRecord> truth = dataset.LoadGroundTruth();
    const std::string tag = "[" + std::to_string(i + 1) + "/" + std::to_string(scenes.size()) + "] ";

    AdaptationExperimentScene scene;
    scene.name = held.name;
    scene.dataset = held.dataset;
    scene.motion = held.motion;
    const DatasetInfo& info = dataset.info();
    scene.train_first = info.first_frame;
    scene.test_end = info.first_frame + info.num_frames;
    scene.train_end =
        scene.train_first + static_cast<int>(std::lround(options.train_fraction * info.num_frames));
    if (scene.train_end - scene.train_first < 2 || scene.test_end - scene.train_end < 2)
      throw std::runtime_error(held.dataset.string() + ": " + std::to_string(info.num_frames) +
                               " frames are too few for a training and a test part of at least 2 frames");
    scene.generic_vertex_error_cm = 100 * sq::ModelVertexError(generic.shape, subject);
    scene.generic_shape = generic.shape;
    scene.subject_shape = subject;
    const fs::path dir = options.out_dir / scene.name;
    fs::create_directories(dir);

    RunOptions run;
    run.config = options.config;
    run.mode = RunOptions::Mode::kTrack;
    run.texture = options.texture;
    run.use_true_masks = options.use_true_masks;
    auto frames_progress = [&](int done, int total) {
      if (done == total || done % std::max(1, total / 5) == 0)
        say(tag + "  frames " + std::to_string(done) + "/" + std::to_string(total));
    };

    // Step 1: the generic recovery of the training part.
    fs::path generic_file;
    if (!options.generic_poses_dir.empty()) {
      generic_file = options.generic_poses_dir / scene.name / "poses-tracked.jsonl";
      if (!fs::is_regular_file(generic_file))
        throw std::runtime_error(generic_file.string() + " does not exist (the generic recovery of " +
                                 held.dataset.string() + ")");
      say(tag + "generic recovery of frames " + std::to_string(scene.train_first) + ".." +
          std::to_string(scene.train_end - 1) + " from " + generic_file.string());
    } else {
      generic_file = dir / "poses-generic-train.jsonl";
      run.out = generic_file;
      run.first_frame = scene.train_first;
      run.num_frames = scene.train_end - scene.train_first;
      say(tag + "step 1: recovering frames " + std::to_string(scene.train_first) + ".." +
          std::to_string(scene.train_end - 1) + " with the generic model");
      RunDataset(dataset, generic, run, frames_progress);
      report.written_files.push_back(generic_file);
    }
    const std::vector<FrameRecord> train_poses =
        DominantPersonRecords(FramesIn(ReadFrameRecords(generic_file), scene.train_first, scene.train_end));
    const std::vector<FrameRecord> train_truth = FramesIn(truth, scene.train_first, scene.train_end);
    scene.generic_train = Evaluate(train_poses, train_truth);
    if (train_poses.size() < 2)
      throw std::runtime_error(generic_file.string() + ": the person is in " + std::to_string(train_poses.size()) +
                               " frames of the training part, too few to adapt");

    // Step 2: one shape per selection method (and repetition), and per
    // optimiser on the frames `ours` selects; the observations of the
    // training frames are built once for all of them.
    AdaptationFrameOptions frame_options;
    frame_options.use_true_masks = options.use_true_masks;
    AdaptationObservations observations(dataset, generic.shape, frame_options);
    auto adapt_shape = [&](adapt::FrameSelectionMethod method, adapt::ShapeOptimizer optimizer, int repetition,
                           const std::string& label) {
      AdaptOptions ao;
      ao.initial_shape = generic.shape;
      ao.person_id = 0;
      ao.max_candidate_frames = options.max_candidate_frames;
      ao.selection.method = method;
      ao.selection.num_frames = options.adapt_frames;
      ao.selection.seed = options.seed + static_cast<std::uint32_t>(repetition);
      ao.shape.seed = options.seed + static_cast<std::uint32_t>(repetition);
      ao.shape.optimizer = optimizer;
      ao.shape.objective.outline_weight = options.outline_weight;
      ao.twins = options.twins;
      ao.poses_source = generic_file.string();
      say(tag + "step 2: adapting (" + label + ")");
      const AdaptResult r = AdaptDatasetShape(observations, train_poses, ao);
      AdaptationExperimentShape s;
      s.label = label;
      s.selection = method;
      s.optimizer = optimizer;
      s.repetition = repetition;
      s.selected_frames = r.selected_frames;
      s.input = Evaluate(FramesOf(train_poses, r.selected_frames), FramesOf(train_truth, r.selected_frames));
      s.vertex_error_cm = 100 * sq::ModelVertexError(r.shape, subject);
      s.objective_before = r.objective_before;
      s.objective_after = r.objective_after;
      s.selection_seconds = r.frames_seconds + r.selection_seconds;
      s.adaptation_seconds = r.adaptation_seconds;
      s.shape = r.shape;
      s.file = dir / ("shape-" + FileLabel(label) + ".json");
      sq::WriteBodyShape(s.file, r.shape);
      report.written_files.push_back(s.file);
      say(tag + "  " + label + ": vertex error " + Fixed(scene.generic_vertex_error_cm, 2) + " -> " +
          Fixed(s.vertex_error_cm, 2) + " cm, input pose error " + Fixed(s.input.mean_cm) + " cm");
      scene.shapes.push_back(std::move(s));
    };
    const adapt::ShapeOptimizer first_optimizer = options.optimizers.front();
    for (adapt::FrameSelectionMethod method : options.selections) {
      const std::string name(adapt::Name(method));
      if (method == adapt::FrameSelectionMethod::kRandom) {
        for (int rep = 0; rep < options.random_repetitions; ++rep)
          adapt_shape(method, first_optimizer, rep,
                      name + "-" + std::to_string(rep + 1) + "of" + std::to_string(options.random_repetitions));
      } else {
        adapt_shape(method, first_optimizer, 0, name);
      }
      if (method == adapt::FrameSelectionMethod::kOurs)
        for (std::size_t o = 1; o < options.optimizers.size(); ++o)
          adapt_shape(method, options.optimizers[o], 0, name + "+" + std::string(adapt::Name(options.optimizers[o])));
    }

    // Step 3: the test part with the generic, the true and each method's
    // shape (random: the repetition nearest to the repetitions' mean error).
    if (options.recover) {
      std::vector<std::pair<std::string, const sq::BodyShape*>> variants = {{"generic", nullptr}};
      if (options.recover_true_shape) variants.emplace_back("true shape", &subject);
      for (adapt::FrameSelectionMethod method : options.selections) {
        const AdaptationExperimentShape* pick = nullptr;
        double mean = 0;
        int n = 0;
        for (const AdaptationExperimentShape& s : scene.shapes)
          if (s.selection == method && s.optimizer == first_optimizer) {
            mean += s.vertex_error_cm;
            ++n;
          }
        mean /= std::max(1, n);
        for (const AdaptationExperimentShape& s : scene.shapes)
          if (s.selection == method && s.optimizer == first_optimizer &&
              (!pick || std::abs(s.vertex_error_cm - mean) < std::abs(pick->vertex_error_cm - mean)))
            pick = &s;
        if (pick) variants.emplace_back(pick->label, &pick->shape);
      }
      const std::vector<FrameRecord> test_truth = FramesIn(truth, scene.train_end, scene.test_end);
      for (const auto& [label, shape] : variants) {
        AdaptationExperimentRecovery rec;
        rec.label = label;
        rec.vertex_error_cm = shape ? 100 * sq::ModelVertexError(*shape, subject) : scene.generic_vertex_error_cm;
        std::optional<RecognitionModel> adapted;
        if (shape) {
          adapt::TreeAdaptationOptions tree_options;
          tree_options.method = adapt::TreeAdaptationOptions::Method::kRerender;
          tree_options.check_nodes = 0;
          adapted = AdaptRecognitionModel(generic, *shape, tree_options);
        }
        run.out = dir / ("poses-test-" + FileLabel(label) + ".jsonl");
        run.first_frame = scene.train_end;
        run.num_frames = scene.test_end - scene.train_end;
        say(tag + "step 3: recovering frames " + std::to_string(scene.train_end) + ".." +
            std::to_string(scene.test_end - 1) + " with the " + label + (shape ? " shape" : " model"));
        const auto t0 = std::chrono::steady_clock::now();
        RunDataset(dataset, adapted ? *adapted : generic, run, frames_progress);
        rec.seconds = SecondsSince(t0);
        rec.evaluation = Evaluate(ReadFrameRecords(run.out), test_truth);
        rec.file = run.out;
        report.written_files.push_back(run.out);
        say(tag + "  " + label + ": " + Cell(rec.evaluation));
        scene.recoveries.push_back(std::move(rec));
      }
    }
    if (options.online) {
      AdaptationExperimentRecovery rec;
      rec.label = "on-line";
      RunOptions online = run;
      online.out = dir / "poses-online.jsonl";
      online.first_frame = scene.train_first;
      online.num_frames = scene.test_end - scene.train_first;
      online.online_adaptation = options.online_options;
      online.online_adaptation.enabled = true;
      online.online_adaptation.frames = options.adapt_frames;
      online.online_adaptation.twins = options.online_options.twins || options.twins;
      online.online_adaptation.shape_out = dir / "shape-online.json";
      say(tag + "on-line adaptation: recovering frames " + std::to_string(scene.train_first) + ".." +
          std::to_string(scene.test_end - 1) + " from the generic model");
      const auto t0 = std::chrono::steady_clock::now();
      const RunSummary summary = RunDataset(dataset, generic, online, frames_progress);
      rec.seconds = SecondsSince(t0);
      rec.vertex_error_cm = 100 * sq::ModelVertexError(summary.final_shape, subject);
      rec.evaluation = Evaluate(ReadFrameRecords(online.out), FramesIn(truth, scene.train_end, scene.test_end));
      rec.file = online.out;
      report.written_files.push_back(online.out);
      report.written_files.push_back(online.online_adaptation.shape_out);
      int adapted = 0;
      for (const OnlineAdaptationStep& s : summary.adaptations) adapted += s.adapted ? 1 : 0;
      for (const OnlineAdaptationStep& s : summary.adaptations)
        say(tag + "  after frame " + std::to_string(s.frame) + ": " +
            (s.adapted ? "adapted, vertex error " + Fixed(s.vertex_error_cm.value_or(std::numeric_limits<double>::quiet_NaN()), 2) + " cm" : s.note));
      say(tag + "  on-line: " + std::to_string(adapted) + " of " + std::to_string(summary.adaptations.size()) +
          " checks adapted, final vertex error " + Fixed(rec.vertex_error_cm, 2) + " cm; test part " +
          Cell(rec.evaluation));
      scene.recoveries.push_back(std::move(rec));
    }
    report.scenes.push_back(std::move(scene));
    // The tables so far (an interrupted run keeps the finished scenes).
    WriteFileAtomically(options.out_dir / "table.md", report.ToMarkdown());
  }
  report.written_files.push_back(options.out_dir / "table.md");
  return report;
}

std::string AdaptationExperimentReport::ToMarkdown() const {
  std::ostringstream s;
  s << "### Frame selection and shape adaptation (training part)\n\n"
    << "| scene | shape | frames selected | their input pose error (cm) | model vertex error (cm) | fit objective | "
       "observations + selection (s) | adaptation (s) |\n|---|---|---|---|---|---|---|---|\n";
  for (const AdaptationExperimentScene& sc : scenes) {
    s << "| " << sc.name << " | generic | frames " << sc.train_first << ".." << sc.train_end - 1 << " (all) | "
      << Cell(sc.generic_train) << " | " << Fixed(sc.generic_vertex_error_cm, 2) << " | | | |\n";
    for (const AdaptationExperimentShape& sh : sc.shapes) {
      std::ostringstream frames;
      if (sh.selection == adapt::FrameSelectionMethod::kNone) {
        frames << sh.selected_frames.size() << " (all)";
      } else {
        for (std::size_t k = 0; k < sh.selected_frames.size(); ++k) frames << (k ? " " : "") << sh.selected_frames[k];
      }
      s << "| " << sc.name << " | " << sh.label << " | " << frames.str() << " | " << Cell(sh.input) << " | "
        << Fixed(sh.vertex_error_cm, 2) << " | " << Fixed(sh.objective_before, 3) << " -> "
        << Fixed(sh.objective_after, 3) << " | " << Fixed(sh.selection_seconds) << " | "
        << Fixed(sh.adaptation_seconds) << " |\n";
    }
  }
  s << "\nObservations (edge maps and distance transforms of the training frames) are built once per scene, so the "
       "first row of a scene carries their time.\n";
  // Means over scenes per method (random: over its repetitions as well).
  std::vector<std::string> methods;
  std::map<std::string, std::vector<const AdaptationExperimentShape*>> by_method;
  double generic_vertex = 0;
  std::vector<const EvaluationResult*> generic_inputs;
  for (const AdaptationExperimentScene& sc : scenes) {
    generic_vertex += sc.generic_vertex_error_cm;
    generic_inputs.push_back(&sc.generic_train);
    for (const AdaptationExperimentShape& sh : sc.shapes) {
      const std::string m = MethodLabel(sh);
      if (!by_method.count(m)) methods.push_back(m);
      by_method[m].push_back(&sh);
    }
  }
  if (!scenes.empty()) {
    s << "\nMeans over " << scenes.size() << " scene(s) (random: over its repetitions too; pose errors pooled over "
      << "person-frames):\n\n| shape | input pose error of the selected frames (cm) | model vertex error (cm), "
      << "mean (std) | adaptation (s) |\n|---|---|---|---|\n";
    s << "| generic | " << Cell(PoolEvaluations(generic_inputs)) << " (all frames) | "
      << Fixed(generic_vertex / scenes.size(), 2) << " | |\n";
    for (const std::string& m : methods) {
      const auto& list = by_method[m];
      std::vector<const EvaluationResult*> inputs;
      double v = 0, v2 = 0, t = 0;
      for (const AdaptationExperimentShape* sh : list) {
        inputs.push_back(&sh->input);
        v += sh->vertex_error_cm;
        v2 += sh->vertex_error_cm * sh->vertex_error_cm;
        t += sh->adaptation_seconds;
      }
      const double n = static_cast<double>(list.size());
      const double mean = v / n, sd = std::sqrt(std::max(0.0, v2 / n - mean * mean));
      s << "| " << m << " | " << Cell(PoolEvaluations(inputs)) << " | " << Fixed(mean, 2) << " (" << Fixed(sd, 2)
        << ") | " << Fixed(t / n) << " |\n";
    }
  }

  if (!scenes.empty()) {
    s << "\n### Body dimensions (cm) per scene\n\nThe dimensions of the anthropometric prior (S9): the generic "
         "model, the subject's true shape and each adapted shape.\n";
    for (const AdaptationExperimentScene& sc : scenes) {
      std::vector<std::pair<std::string, sq::BodyShape>> columns = {{"generic", sc.generic_shape},
                                                                    {"subject", sc.subject_shape}};
      for (const AdaptationExperimentShape& sh : sc.shapes) columns.emplace_back(sh.label, sh.shape);
      s << "\n" << sc.name << ":\n\n" << BodyDimensionsTable(columns);
    }
  }

  bool any_recovery = false;
  for (const AdaptationExperimentScene& sc : scenes) any_recovery |= !sc.recoveries.empty();
  if (any_recovery) {
    s << "\n### Pose error of the test part per shape\n\n"
      << "| scene | shape | model vertex error (cm) | pose error (cm) | seconds |\n|---|---|---|---|---|\n";
    std::vector<std::string> labels;
    std::map<std::string, std::vector<const EvaluationResult*>> by_label;
    for (const AdaptationExperimentScene& sc : scenes)
      for (const AdaptationExperimentRecovery& r : sc.recoveries) {
        s << "| " << sc.name << " (frames " << sc.train_end << ".." << sc.test_end - 1 << ") | " << r.label << " | "
          << Fixed(r.vertex_error_cm, 2) << " | " << Cell(r.evaluation) << " | " << Fixed(r.seconds, 0) << " |\n";
        std::string key = r.label;
        if (key.rfind("random", 0) == 0) key = "random";
        if (!by_label.count(key)) labels.push_back(key);
        by_label[key].push_back(&r.evaluation);
      }
    s << "\nPooled over the scenes' test parts:\n\n| shape | pose error (cm) |\n|---|---|\n";
    for (const std::string& l : labels) s << "| " << l << " | " << Cell(PoolEvaluations(by_label[l])) << " |\n";
  }
  s << "\nPose errors: mean (std) over the matched person-frames, \"turned\" the estimates whose shoulder line is more "
       "than 90 degrees off the truth's, matched / ground-truth person-frames. Model vertex error: (Q11) to the "
       "subject's true shape.\n";
  return s.str();
}

}  // namespace mvpose
