#include "mvpose/optimisation_experiment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <random>
#include <sstream>
#include <stdexcept>

#include "mvpose/atomic_file.h"
#include "mvpose/dataset.h"
#include "mvpose/plot.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/metrics.h"
#include "experiment_text.h"

namespace mvpose {
namespace {

using experiment_text::Fixed;
using experiment_text::SecondsSince;

// (Q10) of a pose of the model's shape against a ground-truth record, cm.
double ErrorCm(const sq::BodyShape& shape, const sq::UpperBodyPose& pose, const PersonRecord& truth) {
  return 100 * sq::PoseDistance(sq::PoseBody(shape, pose).locations, truth.locations);
}

struct Summary {
  int n = 0;
  double before = 0, after = 0;
  int improved = 0;
  void Add(const OptimisationTrial& t) {
    ++n;
    before += t.before_cm;
    after += t.after_cm;
    improved += t.after_cm < t.before_cm;
  }
  std::string Row(const std::string& head) const {
    return "| " + head + " | " + std::to_string(n) + " | " + Fixed(n ? before / n : NAN) + " | " +
           Fixed(n ? after / n : NAN) + " | " + Fixed(n ? 100.0 * improved / n : NAN, 0) + " % |\n";
  }
};

}  // namespace

bool OptimisationExperimentOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (out_dir.empty()) return fail("out_dir is empty");
  if (!held_out.IsValid(why)) return false;
  if (frame_step < 1) return fail("frame_step must be >= 1");
  if (levels.empty()) return fail("levels is empty");
  for (double k : levels)
    if (!(k >= 0) || !std::isfinite(k)) return fail("levels must be finite and >= 0");
  if (!(unit_position_m >= 0) || !(unit_angle_deg >= 0)) return fail("the noise units must be >= 0");
  if (trials < 1) return fail("trials must be >= 1");
  if (!(bin_cm > 0)) return fail("bin_cm must be > 0");
  if (!config.optimise) return fail("local optimisation is off in the configuration (optimise.enabled)");
  return true;
}

std::string OptimisationExperimentReport::ToMarkdown() const {
  std::ostringstream s;
  s << "Local optimisation from perturbed ground truth (the reference's Fig. 3.14): " << trials.size()
    << " trials on " << frames << " person-frames of " << scenes.size() << " scene(s)";
  if (frames_without_person > 0) s << " (" << frames_without_person << " sampled frames without a person blob)";
  s << "; pose error (Q10) against the true locations, cm.\n\n";
  s << "| noise level | trials | before | after | improved |\n|---|---|---|---|---|\n";
  std::map<double, Summary> by_level;
  for (const OptimisationTrial& t : trials) by_level[t.level].Add(t);
  for (const auto& [level, sum] : by_level) s << sum.Row(Fixed(level, 1));
  s << "\n| input error | trials | before | after | improved |\n|---|---|---|---|---|\n";
  std::map<int, Summary> by_bin;
  for (const OptimisationTrial& t : trials) by_bin[static_cast<int>(std::floor(t.before_cm / bin_cm))].Add(t);
  for (const auto& [bin, sum] : by_bin)
    s << sum.Row(Fixed(bin * bin_cm, 0) + "-" + Fixed((bin + 1) * bin_cm, 0) + " cm");
  s << "\n" << Fixed(trials.empty() ? NAN : seconds / static_cast<double>(trials.size()) * 1e3, 1)
    << " ms of optimisation per trial (wall, all workers).\n";
  return s.str();
}

OptimisationExperimentReport RunOptimisationExperiment(const RecognitionModel& model,
                                                       const OptimisationExperimentOptions& options,
                                                       const std::function<void(const std::string&)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("optimisation experiment: " + why);
  const auto say = [&](const std::string& line) {
    if (progress) progress(line);
  };
  std::filesystem::create_directories(options.out_dir);
  OptimisationExperimentReport report;
  report.bin_cm = options.bin_cm;
  report.scenes = PrepareHeldOutScenes(options.held_out, options.out_dir / "scenes", say);
  std::mt19937 rng(options.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const double deg = M_PI / 180;
  for (std::size_t i = 0; i < report.scenes.size(); ++i) {
    const HeldOutScene& held = report.scenes[i];
    const Dataset dataset = OpenHeldOutScene(held);
    const std::vector<FrameRecord> truth = dataset.LoadGroundTruth();
    Recogniser rec(model, dataset.calibration(), options.config);
    if (!options.use_true_masks) rec.Bootstrap(dataset);
    const DatasetInfo& info = dataset.info();
    const std::size_t before = report.trials.size();
    for (int f = info.first_frame; f < info.first_frame + info.num_frames; ++f) {
      // Every frame keeps the background model learning.
      const std::vector<cv::Mat> images = dataset.LoadFrame(f);
      const FramePreprocessing pre = PreprocessDatasetFrame(rec, dataset, f, images, options.use_true_masks);
      if ((f - info.first_frame) % options.frame_step != 0) continue;
      const auto gt = std::find_if(truth.begin(), truth.end(), [&](const FrameRecord& r) { return r.frame == f; });
      if (gt == truth.end() || gt->people.empty()) continue;
      const PersonRecord* person = nullptr;
      const PersonBlob* blob = nullptr;
      for (const PersonBlob& b : pre.blobs)
        if ((person = NearestTruth(*gt, b.foot_point))) {
          blob = &b;
          break;
        }
      std::vector<PersonView> views;
      if (blob) views = rec.MakeViews(*blob);
      if (!person || views.size() < 2) {
        ++report.frames_without_person;
        continue;
      }
      ++report.frames;
      const PersonFrame pf = rec.MakePersonFrame(f, std::move(views), *blob);
      const sq::UpperBodyPose true_pose = person->full_pose.UpperBody();
      std::vector<sq::UpperBodyPose> inputs;
      std::vector<double> levels;
      for (double k : options.levels) {
        for (int t = 0; t < (k > 0 ? options.trials : 1); ++t) {
          sq::UpperBodyPose p = true_pose;
          for (int d = 0; d < sq::kUpperBodyPoseDim; ++d) {
            if (d == sq::pose_index::kHeadTheta) continue;  // fixed in the model
            const double sigma = d < 3 ? k * options.unit_position_m : k * options.unit_angle_deg * deg;
            p[d] += sigma * normal(rng);
          }
          inputs.push_back(p);
          levels.push_back(k);
        }
      }
      const auto t0 = std::chrono::steady_clock::now();
      const std::vector<sq::UpperBodyPose> outputs = rec.OptimisePoses(pf, inputs);
      report.seconds += SecondsSince(t0);
      for (std::size_t k = 0; k < inputs.size(); ++k)
        report.trials.push_back({static_cast<int>(i), f, levels[k], ErrorCm(*pf.shape, inputs[k], *person),
                                 ErrorCm(*pf.shape, outputs[k], *person)});
    }
    say("[" + std::to_string(i + 1) + "/" + std::to_string(report.scenes.size()) + "] " + held.name + ": " +
        std::to_string(report.trials.size() - before) + " trials");
  }

  WriteFileAtomically(options.out_dir / "table.md", report.ToMarkdown());
  std::ostringstream csv;
  csv << "scene,frame,level,before_cm,after_cm\n";
  for (const OptimisationTrial& t : report.trials)
    csv << t.scene << "," << t.frame << "," << t.level << "," << t.before_cm << "," << t.after_cm << "\n";
  WriteFileAtomically(options.out_dir / "trials.csv", csv.str());
  // Mean after against mean before, per level, with the diagonal.
  std::map<double, std::pair<double, double>> sums;
  std::map<double, int> counts;
  for (const OptimisationTrial& t : report.trials) {
    sums[t.level].first += t.before_cm;
    sums[t.level].second += t.after_cm;
    ++counts[t.level];
  }
  PlotSeries after{"after local optimisation (mean per noise level)", {}, {}, cv::Scalar(200, 90, 30)};
  for (const auto& [level, s] : sums) {
    after.x.push_back(s.first / counts[level]);
    after.y.push_back(s.second / counts[level]);
  }
  if (!after.x.empty()) {
    const double top = *std::max_element(after.x.begin(), after.x.end());
    PlotSeries diagonal{"no change", {0, top}, {0, top}, cv::Scalar(150, 150, 150), false};
    PlotOptions po;
    po.title = "Local optimisation from perturbed ground truth";
    po.x_label = "error before (cm)";
    po.y_label = "error after (cm)";
    po.x_min = 0;
    po.y_min = 0;
    WriteImageFile(options.out_dir / "optimisation.png", DrawLinePlot({diagonal, after}, po));
  }
  return report;
}

}  // namespace mvpose
