// Adds a custom likelihood cue to the rendering verifier of an installed
// mvpose (docs/extending.md): a foreground-coverage cue that rewards
// hypotheses whose rendered silhouette outline lies on the person's
// foreground mask in every view. It generates a short synthetic scene,
// builds a tiny exemplar tree in memory (or opens the tree given on the
// command line), runs the recogniser with and without the cue on the same
// pre-processed frames, and prints the best pose of each frame with its
// error against the ground truth.
//
//   mvpose_custom_cue [TREE_FILE]
//
// Exits with a non-zero status if a frame yields no pose, a score is not
// finite, or the cue was never consulted.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <memory>
#include <string>
#include <unistd.h>
#include <vector>

#include <mvpose/cascade.h>
#include <mvpose/dataset.h>
#include <mvpose/exemplar/tree_builder.h>
#include <mvpose/pipeline.h>
#include <mvpose/sq/body.h>
#include <mvpose/sq/metrics.h>
#include <mvpose/synth.h>

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Foreground coverage: the fraction f of the rendered outline's points that
// lie within `tolerance_px` scaled pixels of the person's foreground mask,
// as the log-term weight * log(max(f, floor)). A hypothesis whose arm
// sticks out of the silhouette loses points outside the mask; one that is
// too thin inside the silhouette is not penalised here (the chamfer score
// O_c of the verifier sees that). The tolerance absorbs the mask's voxel
// quantisation (a voxel of the default grid is 5 cm, 2 - 4 scaled pixels).
class ForegroundCoverageCue : public mvpose::RenderCue {
 public:
  ForegroundCoverageCue(double weight, int tolerance_px, double floor)
      : weight_(weight), tolerance_px_(tolerance_px), floor_(floor) {}

  std::string name() const override { return "foreground coverage"; }

  // Called concurrently for many hypotheses (the verifier runs them in
  // parallel): only reads its inputs, and counts calls atomically.
  double LogTerm(const mvpose::PersonFrame& frame, int view, const mvpose::Hypothesis& /*hyp*/,
                 const std::vector<mvpose::exemplar::EdgePoint>& outline) const override {
    calls_.fetch_add(1, std::memory_order_relaxed);
    const double f = Coverage(frame.views.at(view), outline);
    if (f < 0) return 0.0;  // no mask in this view: the cue abstains
    return weight_ * std::log(std::max(f, floor_));
  }

  // The covered fraction in [0, 1]; -1 if the view has no mask. An empty
  // outline (the body renders outside the view's roi) covers nothing.
  double Coverage(const mvpose::PersonView& view, const std::vector<mvpose::exemplar::EdgePoint>& outline) const {
    // The person's foreground over features.edges.roi; both it and the
    // outline are in scaled-image pixels (p_s = scale * p).
    const cv::Mat1b& mask = view.features.location_mask;
    const cv::Rect& roi = view.features.edges.roi;
    if (mask.empty()) return -1;
    if (outline.empty()) return 0;
    int covered = 0;
    for (const mvpose::exemplar::EdgePoint& p : outline)
      if (NearForeground(mask, roi, p.x, p.y)) ++covered;
    return static_cast<double>(covered) / static_cast<double>(outline.size());
  }

  long calls() const { return calls_.load(); }

 private:
  bool NearForeground(const cv::Mat1b& mask, const cv::Rect& roi, int x, int y) const {
    const int cx = x - roi.x, cy = y - roi.y;
    for (int dy = -tolerance_px_; dy <= tolerance_px_; ++dy) {
      const int r = cy + dy;
      if (r < 0 || r >= mask.rows) continue;
      const std::uint8_t* row = mask.ptr<std::uint8_t>(r);
      for (int dx = -tolerance_px_; dx <= tolerance_px_; ++dx) {
        const int c = cx + dx;
        if (c >= 0 && c < mask.cols && row[c]) return true;
      }
    }
    return false;
  }

  double weight_;
  int tolerance_px_;
  double floor_;
  mutable std::atomic<long> calls_{0};
};

struct Best {
  bool found = false;
  double log_score = 0;
  double error_cm = 0;     // d_x to the ground truth
  double coverage = 0;     // mean foreground coverage over the views
};

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc > 2 || (argc == 2 && std::string(argv[1]).starts_with("-"))) {
      std::fprintf(stderr, "usage: %s [TREE_FILE]\n", argv[0]);
      return 2;
    }
    const auto t_start = Clock::now();
    const mvpose::sq::BodyShape shape = mvpose::sq::BodyShape::Generic();

    // 1. A short synthetic scene with ground truth and background plates.
    const std::filesystem::path work =
        std::filesystem::temp_directory_path() / ("mvpose-custom-cue-" + std::to_string(::getpid()));
    mvpose::SynthOptions synth;
    synth.out_dir = work / "scene";
    synth.frames = 6;
    synth.seed = 11;
    synth.width = 390;
    synth.height = 290;
    synth.overwrite = true;
    auto t0 = Clock::now();
    mvpose::GenerateScene(synth);
    std::printf("scene: %d frames, %d x %d, in %.1f s\n", synth.frames, synth.width, synth.height, Since(t0));
    const mvpose::Dataset dataset = mvpose::Dataset::Open(synth.out_dir);

    // 2. The exemplar tree: from a file (with its learned likelihoods, if
    // any), or a tiny one built in memory (the stages then use their
    // documented fallbacks instead of learned likelihoods).
    t0 = Clock::now();
    mvpose::RecognitionModel model;
    if (argc == 2) {
      model = mvpose::RecognitionModel::Load(argv[1], shape);
    } else {
      const auto options = mvpose::exemplar::TreeBuildOptions::Preset("tiny");
      auto tree = std::make_shared<const mvpose::exemplar::ExemplarTree>(
          mvpose::exemplar::ExemplarTree::FromData(mvpose::exemplar::BuildTree(shape, options)));
      model = mvpose::RecognitionModel::FromTree(std::move(tree), shape);
    }
    std::printf("model: %s (%.1f s)\n", model.Describe().c_str(), Since(t0));

    // 3. Two recognisers with the same configuration; one gets the cue.
    // Fewer hypotheses than the reference values, to keep the example fast
    // (the keys are those of `mvpose run --print-config` / `--set`).
    mvpose::PipelineConfig config;
    config.Set("select.max_candidates", "1000");
    config.Set("verify_exemplar.max_keep", "200");
    config.Set("optimise.top", "10");
    mvpose::Recogniser baseline(model, dataset.calibration(), config);
    mvpose::Recogniser with_cue(model, dataset.calibration(), config);
    auto cue = std::make_shared<ForegroundCoverageCue>(/*weight=*/4.0, /*tolerance_px=*/2, /*floor=*/0.05);
    with_cue.render_verifier().AddCue(cue);

    // 4. Pre-process each frame once (the baseline's background model) and
    // run both cascades on the same person views, so that the cue is the
    // only difference. (Recogniser::Process does all of this in one call.)
    baseline.Bootstrap(dataset);
    const std::vector<mvpose::FrameRecord> truth = dataset.LoadGroundTruth();
    const auto describe = [&](mvpose::Recogniser& rec, const mvpose::PersonFrame& pf,
                              const std::vector<mvpose::Hypothesis>& ranked, const mvpose::FrameRecord* gt) {
      Best b;
      if (ranked.empty()) return b;
      const mvpose::Hypothesis& h = ranked.front();
      b.found = std::isfinite(h.log_score);
      b.log_score = h.log_score;
      if (gt && !gt->people.empty()) {
        const mvpose::sq::UpperBodyPose true_pose(
            gt->people.front().full_pose.vector().head<mvpose::sq::kUpperBodyPoseDim>());
        b.error_cm = 100.0 * mvpose::sq::PoseDistance(shape, h.pose, true_pose);
      }
      std::vector<std::vector<mvpose::exemplar::EdgePoint>> outlines;
      rec.render_verifier().Scores(pf, h.pose, &outlines);
      double sum = 0;
      int n = 0;
      for (std::size_t v = 0; v < outlines.size(); ++v) {
        const double f = cue->Coverage(pf.views[v], outlines[v]);
        if (f >= 0) sum += f, ++n;
      }
      b.coverage = n ? sum / n : 0;
      return b;
    };

    // score: log_score of the best hypothesis; d_x: its pose error against
    // the ground truth; cover: its mean foreground coverage over the views.
    std::printf("\n%-5s | %-12s | %-26s | %-26s\n", "frame", "truth", "without the cue", "with the cue");
    std::printf("%-5s | %5s %6s | %8s %8s %8s | %8s %8s %8s\n", "", "x m", "y m", "score", "d_x cm", "cover",
                "score", "d_x cm", "cover");
    bool ok = true;
    double sum_base = 0, sum_cue = 0;
    int frames = 0;
    const mvpose::DatasetInfo& info = dataset.info();
    t0 = Clock::now();
    for (int f = info.first_frame; f < info.first_frame + info.num_frames; ++f) {
      const std::vector<cv::Mat> images = dataset.LoadFrame(f);
      const mvpose::FramePreprocessing pre = baseline.Preprocess(f, images);
      if (pre.blobs.empty()) {
        std::printf("%5d | no person found\n", f);
        ok = false;
        continue;
      }
      const mvpose::PersonBlob& blob = pre.blobs.front();
      const mvpose::PersonFrame pf = baseline.MakePersonFrame(f, baseline.MakeViews(blob), blob);
      mvpose::StageTimings timings;
      const auto ranked_base = baseline.RecognisePerson(pf, &timings, {}, 0);
      const auto ranked_cue = with_cue.RecognisePerson(pf, &timings, {}, 0);
      const mvpose::FrameRecord* gt = nullptr;
      for (const auto& r : truth)
        if (r.frame == f) gt = &r;
      const Best a = describe(baseline, pf, ranked_base, gt);
      const Best b = describe(with_cue, pf, ranked_cue, gt);
      ok = ok && a.found && b.found;
      sum_base += a.error_cm;
      sum_cue += b.error_cm;
      ++frames;
      const Eigen::Vector3d at = gt && !gt->people.empty() ? gt->people.front().position : Eigen::Vector3d::Zero();
      std::printf("%5d | %5.2f %6.2f | %8.2f %8.1f %8.2f | %8.2f %8.1f %8.2f\n", f, at.x(), at.y(), a.log_score,
                  a.error_cm, a.coverage, b.log_score, b.error_cm, b.coverage);
    }
    if (frames > 0)
      std::printf("mean d_x: %.1f cm without, %.1f cm with the cue (%d frames, %.1f s)\n", sum_base / frames,
                  sum_cue / frames, frames, Since(t0));
    std::printf("cue \"%s\" consulted %ld times\n", cue->name().c_str(), cue->calls());
    ok = ok && frames > 0 && cue->calls() > 0;

    std::filesystem::remove_all(work);
    std::printf("total %.1f s\n%s\n", Since(t_start), ok ? "ok" : "FAILED");
    return ok ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
