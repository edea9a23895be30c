#include "mvpose/experiment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "mvpose/atomic_file.h"
#include "mvpose/dataset.h"
#include "mvpose/papf.h"
#include "mvpose/plot.h"
#include "mvpose/synth.h"
#include "mvpose/training.h"
#include "experiment_text.h"

namespace mvpose {
namespace {

using experiment_text::Cell;
using experiment_text::Fixed;
using experiment_text::SecondsSince;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Pooled over the person-frames of several runs.
TrackingExperimentReport::Pooled Pool(const std::vector<const TrackingExperimentRun*>& runs) {
  std::vector<const EvaluationResult*> e;
  for (const TrackingExperimentRun* r : runs) e.push_back(&r->evaluation);
  return PoolEvaluations(e);
}

}  // namespace

bool HeldOutScenes::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (datasets.empty() && count < 1) return fail("scenes must be >= 1 without datasets");
  if (frames < 2) return fail("frames must be >= 2");
  if (clutter < 0 || clutter > 3) return fail("clutter must be in 0..3");
  if (threads < 0) return fail("threads must be >= 0");
  return true;
}

bool TrackingExperimentOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (out_dir.empty()) return fail("out_dir is empty");
  if (!held_out.IsValid(why)) return false;
  if (papf_particles < 1) return fail("papf_particles must be >= 1");
  return true;
}

HeadingSeries HeadingsOverTime(const std::vector<FrameRecord>& ground_truth,
                               const std::vector<const EvaluationResult*>& evaluations) {
  HeadingSeries h;
  std::vector<std::map<int, double>> offsets(evaluations.size());
  for (std::size_t e = 0; e < evaluations.size(); ++e)
    for (const FrameEvaluation& f : evaluations[e]->per_frame) offsets[e][f.frame] = f.heading_offset_deg;
  h.estimates.resize(evaluations.size());
  double unwrapped = 0, previous = kNaN;
  for (const FrameRecord& r : ground_truth) {
    if (r.people.empty()) continue;
    const double heading = ShoulderHeading(r.people.front());
    unwrapped = std::isnan(previous) ? heading : unwrapped + std::remainder(heading - previous, 2 * M_PI);
    previous = heading;
    const double truth_deg = unwrapped * 180 / M_PI;
    h.frame.push_back(r.frame);
    h.truth.push_back(truth_deg);
    for (std::size_t e = 0; e < evaluations.size(); ++e) {
      const auto it = offsets[e].find(r.frame);
      h.estimates[e].push_back(it == offsets[e].end() ? kNaN : truth_deg + it->second);
    }
  }
  return h;
}

double HeadingRangeDegrees(const std::vector<FrameRecord>& ground_truth) {
  const HeadingSeries h = HeadingsOverTime(ground_truth, {});
  if (h.truth.empty()) return 0;
  const auto [lo, hi] = std::minmax_element(h.truth.begin(), h.truth.end());
  return *hi - *lo;
}

std::string SceneReuseMismatch(const DatasetInfo& existing, const SynthOptions& options) {
  const nlohmann::json g = nlohmann::json::parse(existing.generator, nullptr, /*allow_exceptions=*/false);
  if (g.is_object() && g.contains("seed") && g.contains("frames")) {
    if (g["seed"] != options.seed || g["frames"] != options.frames)
      return "generated with seed " + g["seed"].dump() + " and " + g["frames"].dump() + " frames, expected seed " +
             std::to_string(options.seed) + " and " + std::to_string(options.frames);
    return "";
  }
  if (existing.num_frames != options.frames)
    return std::to_string(existing.num_frames) + " frames, expected " + std::to_string(options.frames);
  return "";
}

Dataset OpenHeldOutScene(const HeldOutScene& scene) {
  Dataset dataset = Dataset::Open(scene.dataset);
  if (!dataset.HasGroundTruth())
    throw std::runtime_error(scene.dataset.string() + ": no groundtruth.jsonl (the experiment needs ground truth)");
  return dataset;
}

std::vector<HeldOutScene> PrepareHeldOutScenes(const HeldOutScenes& options, const std::filesystem::path& generate_dir,
                                               const std::function<void(const std::string&)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("held-out scenes: " + why);
  auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  namespace fs = std::filesystem;
  std::vector<HeldOutScene> scenes;
  auto add = [&](const fs::path& dataset, const std::string& motion) {
    std::string name = dataset.filename().string();
    if (name.empty()) name = dataset.parent_path().filename().string();
    scenes.push_back({dataset, std::to_string(scenes.size()) + "-" + name, motion});
  };
  for (const fs::path& d : options.datasets) add(d, "given");
  if (!options.datasets.empty()) return scenes;
  // Even scenes: procedural motion (turns included); odd: motion capture.
  const SceneSeries series{.frames = options.frames,
                           .first_seed = options.first_seed,
                           .cameras = options.cameras,
                           .clutter = options.clutter,
                           .threads = options.threads,
                           .clips = MocapClips(options.shared_dir),
                           .clip_stride = 11,
                           .clip_offset = 3};
  for (int i = 0; i < options.count; ++i) {
    const SynthOptions so = series.Scene(i, generate_dir / ("scene" + std::to_string(i)));
    const std::string motion = so.motion == "procedural" ? so.motion : fs::path(so.motion).filename().string();
    const std::string tag = "scene " + std::to_string(i + 1) + "/" + std::to_string(options.count) + ": ";
    if (fs::exists(so.out_dir / "dataset.json") && fs::exists(so.out_dir / "groundtruth.jsonl")) {
      // A scene of an earlier (interrupted) run in the same folder is
      // reused if it was generated with the same seed and frame count.
      const std::string mismatch = SceneReuseMismatch(Dataset::Open(so.out_dir).info(), so);
      if (!mismatch.empty())
        throw std::runtime_error(so.out_dir.string() + ": an existing scene, " + mismatch +
                                 " (remove it or choose another --out)");
      say(tag + "reusing " + so.out_dir.string());
    } else {
      say(tag + "generating " + std::to_string(so.frames) + " frames, seed " + std::to_string(so.seed) + ", motion " +
          motion);
      GenerateScene(so);
    }
    add(so.out_dir, motion);
  }
  return scenes;
}

TrackingExperimentReport RunTrackingExperiment(const RecognitionModel& model, const TrackingExperimentOptions& options,
                                               const std::function<void(const std::string&)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("tracking experiment: " + why);
  auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  namespace fs = std::filesystem;
  fs::create_directories(options.out_dir);
  TrackingExperimentReport report;
  report.has_papf = options.papf;

  // 1. The scenes.
  const std::vector<HeldOutScene> scenes = PrepareHeldOutScenes(options.held_out, options.out_dir / "scenes", say);

  // 2. Both trackers on every scene.
  for (std::size_t i = 0; i < scenes.size(); ++i) {
    const Dataset dataset = OpenHeldOutScene(scenes[i]);
    const std::vector<FrameRecord> truth = dataset.LoadGroundTruth();
    TrackingExperimentScene scene;
    scene.name = scenes[i].name;
    scene.dataset = scenes[i].dataset;
    scene.motion = scenes[i].motion;
    scene.frames = dataset.info().num_frames;
    scene.turn_degrees = HeadingRangeDegrees(truth);
    const fs::path dir = options.out_dir / scene.name;
    fs::create_directories(dir);
    const std::string tag = "[" + std::to_string(i + 1) + "/" + std::to_string(scenes.size()) + "] ";

    RunOptions run;
    run.out = dir / "poses-tracked.jsonl";
    run.detections_only_out = dir / "poses-detections.jsonl";
    run.config = options.config;
    run.mode = RunOptions::Mode::kTrack;
    run.texture = options.texture;
    run.use_true_masks = options.use_true_masks;
    say(tag + "tracking " + scenes[i].dataset.string() + " (" + std::to_string(scene.frames) + " frames)");
    const auto t0 = std::chrono::steady_clock::now();
    RunDataset(dataset, model, run, [&](int done, int total) {
      if (done == total || done % std::max(1, total / 5) == 0)
        say(tag + "  frames " + std::to_string(done) + "/" + std::to_string(total));
    });
    const double track_seconds = SecondsSince(t0);
    scene.predictions.evaluation = Evaluate(ReadFrameRecords(run.out), truth);
    scene.detections.evaluation = Evaluate(ReadFrameRecords(run.detections_only_out), truth);
    scene.predictions.seconds = scene.detections.seconds = track_seconds;
    report.written_files.push_back(run.out);
    report.written_files.push_back(run.detections_only_out);

    if (options.papf) {
      PapfRunOptions papf;
      papf.out = dir / "poses-papf.jsonl";
      papf.config = options.config;
      papf.papf.particles = options.papf_particles;
      papf.use_true_masks = options.use_true_masks;
      say(tag + "PAPF baseline (" + std::to_string(options.papf_particles) + " particles x 4 layers)");
      const auto t1 = std::chrono::steady_clock::now();
      RunPapf(dataset, model, papf, [&](int done, int total) {
        if (done == total || done % std::max(1, total / 5) == 0)
          say(tag + "  frames " + std::to_string(done) + "/" + std::to_string(total));
      });
      scene.papf.seconds = SecondsSince(t1);
      scene.papf.evaluation = Evaluate(ReadFrameRecords(papf.out), truth);
      scene.has_papf = true;
      report.written_files.push_back(papf.out);
    }

    // Error over time.
    std::vector<PlotSeries> series;
    auto add = [&](const std::string& label, const EvaluationResult& e, cv::Scalar colour) {
      PlotSeries s;
      s.label = label + " " + Fixed(e.mean_cm) + " cm";
      for (const FrameEvaluation& f : e.per_frame) {
        s.x.push_back(f.frame);
        s.y.push_back(f.mean_cm);
      }
      s.colour = colour;
      s.markers = false;
      series.push_back(std::move(s));
    };
    add("detections only", scene.detections.evaluation, cv::Scalar(60, 160, 60));
    add("detections + predictions", scene.predictions.evaluation, cv::Scalar(200, 90, 30));
    if (scene.has_papf) add("PAPF", scene.papf.evaluation, cv::Scalar(40, 40, 200));
    PlotOptions po;
    po.title = scene.name + ": pose error over time (" + scene.motion + ", true heading range " +
               Fixed(scene.turn_degrees, 0) + " deg)";
    po.x_label = "frame";
    po.y_label = "pose error (cm)";
    po.y_min = 0;
    po.threshold = 10;
    po.threshold_label = "10 cm";
    const fs::path plot = dir / "error.png";
    WriteImageFile(plot, DrawLinePlot(series, po));
    report.written_files.push_back(plot);

    // Heading over time: does a tracker follow the turns?
    {
      std::vector<const EvaluationResult*> evaluations = {&scene.detections.evaluation,
                                                          &scene.predictions.evaluation};
      if (scene.has_papf) evaluations.push_back(&scene.papf.evaluation);
      const HeadingSeries h = HeadingsOverTime(truth, evaluations);
      std::vector<PlotSeries> lines;
      auto line = [&](const std::string& label, const std::vector<double>& y, cv::Scalar colour) {
        PlotSeries s;
        s.label = label;
        s.x.assign(h.frame.begin(), h.frame.end());
        s.y = y;
        s.colour = colour;
        s.markers = false;
        lines.push_back(std::move(s));
      };
      line("ground truth", h.truth, cv::Scalar(30, 30, 30));
      line("detections only", h.estimates[0], cv::Scalar(60, 160, 60));
      line("detections + predictions", h.estimates[1], cv::Scalar(200, 90, 30));
      if (scene.has_papf) line("PAPF", h.estimates[2], cv::Scalar(40, 40, 200));
      PlotOptions hp;
      hp.title = scene.name + ": heading over time (turned front/back: 180 deg off the truth)";
      hp.x_label = "frame";
      hp.y_label = "heading (deg)";
      const fs::path heading_plot = dir / "heading.png";
      WriteImageFile(heading_plot, DrawLinePlot(lines, hp));
      report.written_files.push_back(heading_plot);
    }
    say(tag + "detections only " + Fixed(scene.detections.evaluation.mean_cm) + " cm, + predictions " +
        Fixed(scene.predictions.evaluation.mean_cm) + " cm" +
        (scene.has_papf ? ", PAPF " + Fixed(scene.papf.evaluation.mean_cm) + " cm" : std::string()));
    report.scenes.push_back(std::move(scene));

    // The table so far (an interrupted run keeps the finished scenes).
    std::vector<const TrackingExperimentRun*> det, pred, pf;
    for (const TrackingExperimentScene& s : report.scenes) {
      det.push_back(&s.detections);
      pred.push_back(&s.predictions);
      if (s.has_papf) pf.push_back(&s.papf);
    }
    report.detections = Pool(det);
    report.predictions = Pool(pred);
    report.papf = Pool(pf);
    WriteFileAtomically(options.out_dir / "table.md", report.ToMarkdown());
  }
  report.written_files.push_back(options.out_dir / "table.md");
  return report;
}

std::string TrackingExperimentReport::ToMarkdown() const {
  std::ostringstream s;
  s << "| scene | motion | frames | heading range (deg) | detections only (cm) | detections + predictions (cm) |"
    << (has_papf ? " PAPF (cm) |" : "") << "\n";
  s << "|---|---|---|---|---|---|" << (has_papf ? "---|" : "") << "\n";
  for (const TrackingExperimentScene& sc : scenes) {
    s << "| " << sc.name << " | " << sc.motion << " | " << sc.frames << " | " << Fixed(sc.turn_degrees, 0) << " | "
      << Cell(sc.detections.evaluation) << " | " << Cell(sc.predictions.evaluation) << " |";
    if (has_papf) s << " " << (sc.has_papf ? Cell(sc.papf.evaluation) : std::string("-")) << " |";
    s << "\n";
  }
  int frames = 0;
  for (const TrackingExperimentScene& sc : scenes) frames += sc.frames;
  s << "| **all** | | " << frames << " | | " << Cell(detections) << " | "
    << Cell(predictions) << " |" << (has_papf ? " " + Cell(papf) + " |" : "") << "\n";
  s << "\nmean (std) pose error over the matched person-frames; \"turned\": estimates whose shoulder line is more "
       "than 90 degrees off the truth's (front/back confusion); matched / ground-truth person-frames (a frame "
       "without an estimate, e.g. no person blob, is not in the error).\n";
  return s.str();
}

}  // namespace mvpose
