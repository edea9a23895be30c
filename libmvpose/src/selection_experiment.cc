#include "mvpose/selection_experiment.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <sstream>
#include <stdexcept>

#include "mvpose/adaptation.h"
#include "mvpose/atomic_file.h"
#include "mvpose/dataset.h"
#include "mvpose/sq/metrics.h"
#include "experiment_text.h"

namespace mvpose {
namespace {

using experiment_text::Fixed;

struct MeanStd {
  double mean = NAN, std = NAN;
};
MeanStd Stats(const std::vector<double>& v) {
  MeanStd m;
  if (v.empty()) return m;
  double s = 0, s2 = 0;
  for (double x : v) s += x, s2 += x * x;
  m.mean = s / v.size();
  m.std = std::sqrt(std::max(0.0, s2 / v.size() - m.mean * m.mean));
  return m;
}

}  // namespace

bool SelectionExperimentOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (out_dir.empty()) return fail("out_dir is empty");
  if (!held_out.IsValid(why)) return false;
  if (methods.empty()) return fail("methods is empty");
  if (trials < 1) return fail("trials must be >= 1");
  if (adapt_frames < 1) return fail("adapt_frames must be >= 1");
  if (!(position_sigma_m >= 0) || !(angle_sigma_deg >= 0)) return fail("the noise sigmas must be >= 0");
  if (frame_step < 1) return fail("frame_step must be >= 1");
  return true;
}

std::string SelectionExperimentReport::ToMarkdown() const {
  std::ostringstream s;
  s << "Frame selection from noisy ground truth (the reference's Table 5.4): " << scenes.size() << " scene(s), "
    << candidate_frames << " candidate frames; mean pose vertex error of the chosen frames, cm, mean (std over "
       "trials; `none`: over frames).\n\n";
  s << "| method | trials | error of the chosen frames | selection time | frames of the first trial |\n"
       "|---|---|---|---|---|\n";
  std::map<adapt::FrameSelectionMethod, std::vector<const SelectionTrial*>> by_method;
  for (const SelectionTrial& t : trials) by_method[t.method].push_back(&t);
  for (const auto& [method, list] : by_method) {
    std::vector<double> errors;
    double seconds = 0;
    for (const SelectionTrial* t : list) errors.push_back(t->error_cm), seconds += t->seconds;
    MeanStd m = Stats(errors);
    std::string frames;
    if (method == adapt::FrameSelectionMethod::kNone) {
      // As the reference: the spread over the frames (mean over trials).
      double spread = 0;
      for (const SelectionTrial* t : list) spread += t->spread_cm;
      m.std = spread / static_cast<double>(list.size());
      frames = "all";
    } else {
      for (std::size_t k = 0; k < list.front()->frames.size(); ++k)
        frames += (k ? ", " : "") + std::to_string(list.front()->frames[k]);
    }
    s << "| " << adapt::Name(method) << " | " << list.size() << " | " << Fixed(m.mean) << " ("
      << (std::isfinite(m.std) ? Fixed(m.std) : std::string("-")) << ") | " << Fixed(seconds / list.size(), 2)
      << " s | " << frames << " |\n";
  }
  return s.str();
}

SelectionExperimentReport RunSelectionExperiment(const SelectionExperimentOptions& options,
                                                 const std::function<void(const std::string&)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("selection experiment: " + why);
  const auto say = [&](const std::string& line) {
    if (progress) progress(line);
  };
  std::filesystem::create_directories(options.out_dir);
  SelectionExperimentReport report;
  report.scenes = PrepareHeldOutScenes(options.held_out, options.out_dir / "scenes", say);
  const sq::BodyShape generic = sq::BodyShape::Generic();
  const double deg = M_PI / 180;
  for (std::size_t i = 0; i < report.scenes.size(); ++i) {
    const HeldOutScene& held = report.scenes[i];
    const Dataset dataset = OpenHeldOutScene(held);
    const sq::BodyShape subject = RequireSubjectShape(dataset, 0);
    // Candidates: the frames where person 0 has a full-body ground truth.
    std::vector<int> frames;
    std::vector<sq::FullBodyPose> truth;
    int seen = 0;
    for (const FrameRecord& r : dataset.LoadGroundTruth()) {
      const auto it = std::find_if(r.people.begin(), r.people.end(), [](const PersonRecord& p) { return p.id == 0; });
      if (it == r.people.end() || it->pose_dim < sq::kFullBodyPoseDim) continue;
      if (seen++ % options.frame_step != 0) continue;
      frames.push_back(r.frame);
      truth.push_back(it->full_pose);
    }
    if (static_cast<int>(frames.size()) < options.adapt_frames)
      throw std::runtime_error(held.dataset.string() + ": person 0 has a full-body ground truth in " +
                               std::to_string(frames.size()) + " candidate frames, fewer than F = " +
                               std::to_string(options.adapt_frames));
    report.candidate_frames += static_cast<int>(frames.size());
    AdaptationFrameOptions fo;
    fo.use_true_masks = options.use_true_masks;
    fo.colour = false;  // the selection uses contours only
    const AdaptationFrameBuilder builder(dataset, generic, fo);
    for (int t = 0; t < options.trials; ++t) {
      std::mt19937 rng(options.seed + 100003u * static_cast<std::uint32_t>(i) + static_cast<std::uint32_t>(t));
      std::normal_distribution<double> normal(0.0, 1.0);
      std::vector<adapt::AdaptationFrame> observed;
      std::vector<double> error_cm;
      for (std::size_t k = 0; k < frames.size(); ++k) {
        sq::FullBodyPose noisy = truth[k];
        for (int d = 0; d < sq::kFullBodyPoseDim; ++d) {
          if (d == sq::pose_index::kHeadTheta) continue;  // fixed in the model
          noisy[d] += (d < 3 ? options.position_sigma_m : options.angle_sigma_deg * deg) * normal(rng);
        }
        observed.push_back(builder.Build(frames[k], noisy, /*with_colour=*/false));
        error_cm.push_back(100 * sq::PosedVertexError(generic, noisy.UpperBody(), subject, truth[k].UpperBody()));
      }
      double all = 0;
      for (double e : error_cm) all += e;
      all /= static_cast<double>(error_cm.size());
      adapt::FrameSelectionOptions so;
      so.num_frames = options.adapt_frames;
      so.seed = options.seed + static_cast<std::uint32_t>(t);
      const adapt::FrameSelectionEnergy energy(generic, observed, so);
      for (adapt::FrameSelectionMethod method : options.methods) {
        so.method = method;
        const adapt::FrameSelectionResult r = adapt::SelectFrames(energy, so);
        SelectionTrial st;
        st.scene = static_cast<int>(i);
        st.method = method;
        st.trial = t;
        std::vector<double> chosen;
        for (int k : r.selected) {
          st.frames.push_back(frames[k]);
          chosen.push_back(error_cm[k]);
        }
        const MeanStd c = Stats(chosen);
        st.error_cm = c.mean;
        st.spread_cm = c.std;
        st.all_frames_cm = all;
        st.seconds = energy.precompute_seconds() + r.search_seconds;
        report.trials.push_back(std::move(st));
      }
      if ((t + 1) % 10 == 0 || t + 1 == options.trials)
        say("[" + std::to_string(i + 1) + "/" + std::to_string(report.scenes.size()) + "] " + held.name + ": " +
            std::to_string(t + 1) + "/" + std::to_string(options.trials) + " trials");
    }
  }
  WriteFileAtomically(options.out_dir / "table.md", report.ToMarkdown());
  std::ostringstream csv;
  csv << "scene,method,trial,error_cm,all_frames_cm,seconds,frames\n";
  for (const SelectionTrial& t : report.trials) {
    csv << t.scene << "," << adapt::Name(t.method) << "," << t.trial << "," << t.error_cm << "," << t.all_frames_cm
        << "," << t.seconds << ",";
    for (std::size_t k = 0; k < t.frames.size(); ++k) csv << (k ? " " : "") << t.frames[k];
    csv << "\n";
  }
  WriteFileAtomically(options.out_dir / "trials.csv", csv.str());
  return report;
}

}  // namespace mvpose
