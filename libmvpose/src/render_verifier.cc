#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <opencv2/imgproc.hpp>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "mvpose/cascade.h"
#include "mvpose/exemplar/chamfer.h"

namespace mvpose {
namespace {

// The score at which a class density peaks.
double Mode(const exemplar::Density& d) {
  return d.family == exemplar::DensityFamily::kLogNormal ? std::exp(d.mu - d.sigma * d.sigma) : d.mu;
}

}  // namespace

sq::View ScaledView(const PersonView& view) {
  const sq::Camera& c = *view.camera;
  Eigen::Matrix3d K = c.K();
  K.row(0) *= view.scale;
  K.row(1) *= view.scale;
  const int w = std::max(1, static_cast<int>(std::ceil(c.width() * view.scale)));
  const int h = std::max(1, static_cast<int>(std::ceil(c.height() * view.scale)));
  const sq::Camera scaled(c.name(), w, h, K, c.R(), c.center(), c.distortion());
  return sq::View::Perspective(scaled);
}

std::vector<exemplar::EdgePoint> RenderOutline(const sq::Raycaster::Scene& scene, const sq::View& view,
                                               const cv::Rect& roi, int cut_row, int orientation_bins) {
  std::vector<exemplar::EdgePoint> out;
  const sq::RoiImage<std::uint8_t> sil =
      scene.Silhouette(view, sq::PixelRect(roi.x, roi.y, roi.width, roi.height));
  if (sil.empty()) return out;
  const cv::Mat1b img(sil.roi.height, sil.roi.width, const_cast<std::uint8_t*>(sil.data.data()));
  cv::Mat1f blurred, gx, gy;
  img.convertTo(blurred, CV_32F);
  cv::GaussianBlur(blurred, blurred, cv::Size(5, 5), 1.0);
  cv::Sobel(blurred, gx, CV_32F, 1, 0, 3);
  cv::Sobel(blurred, gy, CV_32F, 0, 1, 3);
  for (int y = 0; y < img.rows; ++y) {
    const int iy = y + sil.roi.y;
    if (iy > cut_row) break;
    for (int x = 0; x < img.cols; ++x) {
      if (!img(y, x)) continue;
      const bool boundary = (x > 0 && !img(y, x - 1)) || (x + 1 < img.cols && !img(y, x + 1)) ||
                            (y > 0 && !img(y - 1, x)) || (y + 1 < img.rows && !img(y + 1, x));
      if (!boundary) continue;
      exemplar::EdgePoint p;
      p.x = static_cast<std::int16_t>(x + sil.roi.x);
      p.y = static_cast<std::int16_t>(iy);
      p.bin = static_cast<std::uint8_t>(
          exemplar::OrientationBin(std::atan2(gy(y, x), gx(y, x)), orientation_bins));
      out.push_back(p);
    }
  }
  return out;
}

RenderVerifier::RenderVerifier(RenderVerifierOptions options, const sq::BodyShape& shape)
    : options_(options) {
  SetShape(shape);
}

void RenderVerifier::SetShape(const sq::BodyShape& shape) {
  sq::RaycasterOptions ro;
  ro.mesh_spacing = options_.mesh_spacing;
  raycaster_ = std::make_unique<sq::Raycaster>(shape, ro);
}

RenderVerifier::~RenderVerifier() = default;

void RenderVerifier::ScoreFromViews(const PersonFrame& frame, const std::vector<float>& scores, Hypothesis* hyp,
                                    bool monotone_likelihood) {
  const exemplar::DensitySet* set = frame.render_likelihoods;
  const exemplar::Density* target = set ? set->Find(kTargetDensity) : nullptr;
  double log_post = 0, log_lik = 0;
  if (target && frame.render_ratio && !frame.render_ratio->empty()) {
    const double log_prior_odds = std::log1p(-frame.render_prior_target) - std::log(frame.render_prior_target);
    const double lowest = monotone_likelihood ? Mode(*target) : 0.0;
    for (float s : scores) {
      const double o = std::max(1e-3, static_cast<double>(s));
      // (M3): p(+|O) = 1 / (1 + p(-)/p(+) * p(O|-)/p(O|+)), multiplied over views (M4).
      const double a = log_prior_odds - (*frame.render_ratio)(o);
      log_post -= a > 30 ? a : std::log1p(std::exp(a));
      log_lik += target->LogPdf(std::max(o, lowest));  // (M5)
    }
  } else {
    // Untrained: a monotone stand-in (the negated sum of scores), documented.
    for (float s : scores) log_post -= s;
    log_lik = log_post;
  }
  hyp->render_scores = scores;
  hyp->log_render = log_post;
  hyp->log_likelihood = log_lik;
}

namespace {

// O_c of a posed scene in every view, with the outlines.
std::vector<float> ScoreViews(const sq::Raycaster::Scene& scene, const std::vector<sq::View>& views,
                              const PersonFrame& frame, const sq::UpperBodyPose& pose, float crop_pixels,
                              std::vector<std::vector<exemplar::EdgePoint>>* outlines) {
  std::vector<float> scores;
  for (std::size_t c = 0; c < frame.views.size(); ++c) {
    const PersonView& v = frame.views[c];
    const int bins = v.features.edges.orientation_bins;
    Eigen::Vector2d cut;
    int cut_row = std::numeric_limits<int>::max();
    if (v.ProjectScaled(Eigen::Vector3d(pose.position().x(), pose.position().y(), frame.torso_cut_height), &cut))
      cut_row = static_cast<int>(std::floor(cut.y()));
    std::vector<exemplar::EdgePoint> outline = RenderOutline(scene, views[c], v.features.edges.roi, cut_row, bins);
    float o = v.features.dt.truncation() * 2;  // nothing of the body in the roi
    if (!outline.empty()) {
      // (E3) with the outline's own DT (orientation tolerance 1, margin 12),
      // computed at the few scene edge points in its roi only.
      o = exemplar::ChamferBiDirect(outline, 0, 0, v.features.edges, v.features.dt, 1, v.features.dt.truncation(), 12,
                                    crop_pixels)
              .total();
    }
    scores.push_back(o);
    if (outlines) outlines->push_back(std::move(outline));
  }
  return scores;
}

}  // namespace

std::vector<float> RenderVerifier::Scores(const PersonFrame& frame, const sq::UpperBodyPose& pose,
                                          std::vector<std::vector<exemplar::EdgePoint>>* outlines) const {
  auto scene = raycaster_->NewScene(sq::PoseBody(raycaster_->shape(), pose.ToFullBody()));
  std::vector<sq::View> views;
  for (const PersonView& v : frame.views) views.push_back(ScaledView(v));
  return ScoreViews(*scene, views, frame, pose, options_.crop_pixels, outlines);
}

void RenderVerifier::Verify(const PersonFrame& frame, std::vector<Hypothesis>* hyps) {
  Score(frame, hyps);
  RankAndSuppress(hyps, 0.0, options_.max_keep);
}

void RenderVerifier::Score(const PersonFrame& frame, std::vector<Hypothesis>* hyps) const {
  std::vector<sq::View> views;
  for (const PersonView& v : frame.views) views.push_back(ScaledView(v));
  tbb::enumerable_thread_specific<std::unique_ptr<sq::Raycaster::Scene>> scenes(
      [&] { return raycaster_->NewScene(); });
  tbb::parallel_for(std::size_t{0}, hyps->size(), [&](std::size_t i) {
    Hypothesis& h = (*hyps)[i];
    auto& scene = scenes.local();
    scene->SetPose(sq::PoseBody(raycaster_->shape(), h.pose.ToFullBody()));
    std::vector<std::vector<exemplar::EdgePoint>> outlines;
    const std::vector<float> scores =
        ScoreViews(*scene, views, frame, h.pose, options_.crop_pixels, cues_.empty() ? nullptr : &outlines);
    double cue_sum = 0;
    for (const auto& cue : cues_)
      for (std::size_t c = 0; c < frame.views.size(); ++c)
        cue_sum += cue->LogTerm(frame, static_cast<int>(c), h, outlines[c]);
    ScoreFromViews(frame, scores, &h, options_.monotone_likelihood);
    h.log_cues = cue_sum;
    h.log_score = h.log_render + cue_sum + (options_.exemplar_evidence ? h.log_exemplar : 0.0);
  });
}

}  // namespace mvpose
