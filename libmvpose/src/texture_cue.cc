#include "mvpose/texture_cue.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <numbers>
#include <random>
#include <sstream>
#include <stdexcept>
#include <utility>

#include <tbb/enumerable_thread_specific.h>

#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/tracking/transition_model.h"

namespace mvpose {

bool TextureCueOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = "TextureCueOptions: " + m;
    return false;
  };
  if (!(std::isfinite(rho) && rho >= 0)) return fail("rho must be finite and >= 0");
  if (delay < 0) return fail("delay must be >= 0");
  if (colour_box < 1) return fail("colour_box must be >= 1");
  if (min_common_texels < 1) return fail("min_common_texels must be >= 1");
  if (!(std::isfinite(no_overlap_score) && no_overlap_score >= 0))
    return fail("no_overlap_score must be finite and >= 0");
  if (!(std::isfinite(untrained_weight) && untrained_weight >= 0))
    return fail("untrained_weight must be finite and >= 0");
  if (!(std::isfinite(association_distance) && association_distance > 0))
    return fail("association_distance must be finite and > 0");
  if (max_people < 1) return fail("max_people must be >= 1");
  if (!(std::isfinite(orientation_speed) && orientation_speed >= 0))
    return fail("orientation_speed must be finite and >= 0");
  if (orientation_frames < 1) return fail("orientation_frames must be >= 1");
  if (!(orientation_max_angle_deg > 0 && orientation_max_angle_deg <= 180))
    return fail("orientation_max_angle_deg must be in (0, 180]");
  std::string inner;
  if (!model.IsValid(&inner)) return fail(inner);
  if (!surface.IsValid(&inner)) return fail(inner);
  return true;
}

const Hypothesis* TexturePoseFacingMotion(const std::vector<const std::vector<Hypothesis>*>& lists,
                                          const Hypothesis& reference, const Eigen::Vector3d& motion,
                                          double max_angle_deg) {
  constexpr int kTorso = static_cast<int>(sq::Location::kTorsoCentre);
  const double max_angle = max_angle_deg * std::numbers::pi / 180.0;
  const Eigen::Vector3d& centre = reference.locations[kTorso];
  for (const std::vector<Hypothesis>* list : lists) {
    if (!list) continue;
    for (const Hypothesis& h : *list) {
      if ((h.locations[kTorso] - centre).head<2>().norm() > 0.3) continue;
      if (tracking::TransitionModel::FacingAngle(h.locations, motion) <= max_angle) return &h;
    }
  }
  return nullptr;
}

std::vector<adapt::ColourView> ColourViewsOf(const PersonFrame& frame, int colour_box) {
  std::vector<adapt::ColourView> out;
  for (std::size_t v = 0; v < frame.views.size(); ++v) {
    const PersonView& pv = frame.views[v];
    if (pv.colour.empty()) continue;
    const cv::Rect& roi = pv.features.edges.roi;
    if (pv.colour.size() != roi.size()) {
      throw std::invalid_argument(
          "ColourViewsOf: view " + std::to_string(v) + ": colour crop is " +
          std::to_string(pv.colour.cols) + " x " + std::to_string(pv.colour.rows) +
          ", expected the size of features.edges.roi (" + std::to_string(roi.width) + " x " +
          std::to_string(roi.height) + ")");
    }
    out.push_back(adapt::MakeColourView(pv.camera, pv.colour, roi.tl(), pv.scale, colour_box));
  }
  return out;
}

namespace {

// The colour views of one frame, kept with the crops they were made from.
// Holding the crops' headers keeps their buffers alive, so a later frame's
// crop cannot reuse the address of a cached one: equal data pointers mean
// the same crop.
struct ViewCache {
  std::vector<cv::Mat> crops;
  std::vector<const sq::Camera*> cameras;
  std::vector<cv::Rect> rois;
  std::vector<double> scales;
  std::vector<adapt::ColourView> views;

  bool Matches(const PersonFrame& frame) const {
    std::size_t k = 0;
    for (const PersonView& pv : frame.views) {
      if (pv.colour.empty()) continue;
      if (k >= crops.size()) return false;
      if (crops[k].data != pv.colour.data || crops[k].size() != pv.colour.size() ||
          cameras[k] != pv.camera || rois[k] != pv.features.edges.roi || scales[k] != pv.scale)
        return false;
      ++k;
    }
    return k == crops.size();
  }
};

// log p(+|O) = -log(1 + exp(a)) without overflow.
double LogSigmoidOfMinus(double a) { return a > 30 ? -a : -std::log1p(std::exp(a)); }

}  // namespace

// The texture of one person.
struct PersonTexture {
  explicit PersonTexture(const adapt::TextureModelOptions& options) : model(options) {}
  adapt::TextureModel model;
  std::vector<std::uint8_t> wanted;  // model.PresentMask()
  int frames_learned = 0;
  Eigen::Vector2d position = Eigen::Vector2d::Zero();  // foot point of the last frame learned
  std::int64_t last_learned = 0;                       // Learn call count then
};

struct TextureCue::Impl {
  TextureCueOptions options;
  std::shared_ptr<const adapt::TextureSurface> surface;
  std::vector<PersonTexture> people;
  int last_person = -1;  // updated by the last Learn
  std::int64_t learn_calls = 0;
  adapt::TextureModel empty_model;
  bool has_classes = false;
  exemplar::MonotoneLogRatio ratio;
  double prior_target = 0.5;

  mutable tbb::enumerable_thread_specific<std::unique_ptr<adapt::TextureSampler>> samplers;
  mutable std::mutex cache_mutex;
  mutable std::shared_ptr<const ViewCache> cache;

  Impl(const sq::BodyShape& shape, const TextureCueOptions& o)
      : options(o),
        surface(std::make_shared<const adapt::TextureSurface>(shape, o.surface)),
        empty_model(o.model),
        samplers([this] { return std::make_unique<adapt::TextureSampler>(surface); }) {}

  adapt::TextureSampler& Sampler() const { return *samplers.local(); }

  // The person model nearest the frame's foot point within
  // association_distance, or -1.
  int PersonAt(const PersonFrame& frame) const {
    int best = -1;
    double best_distance = options.association_distance;
    for (std::size_t k = 0; k < people.size(); ++k) {
      const double d = (people[k].position - frame.foot_point.head<2>()).norm();
      if (d <= best_distance) {
        best = static_cast<int>(k);
        best_distance = d;
      }
    }
    return best;
  }

  std::shared_ptr<const ViewCache> Views(const PersonFrame& frame) const {
    std::lock_guard<std::mutex> lock(cache_mutex);
    if (cache && cache->Matches(frame)) return cache;
    auto fresh = std::make_shared<ViewCache>();
    fresh->views = ColourViewsOf(frame, options.colour_box);
    for (const PersonView& pv : frame.views) {
      if (pv.colour.empty()) continue;
      fresh->crops.push_back(pv.colour);
      fresh->cameras.push_back(pv.camera);
      fresh->rois.push_back(pv.features.edges.roi);
      fresh->scales.push_back(pv.scale);
    }
    cache = std::move(fresh);
    return cache;
  }

  // The score entering (A6): the match, or no_overlap_score with too few
  // common texels.
  double EffectiveScore(const adapt::TextureMatch& m) const {
    if (m.common < options.min_common_texels || !std::isfinite(m.score))
      return options.no_overlap_score;
    return m.score;
  }

  double LogPosterior(double score) const {
    // (A6) p_T(+|O) = 1 / (1 + p(-)/p(+) * p(O|-)/p(O|+)).
    const double log_prior_odds = std::log1p(-prior_target) - std::log(prior_target);
    return LogSigmoidOfMinus(log_prior_odds - ratio(std::max(1e-3, score)));
  }
};

TextureCue::TextureCue(const sq::BodyShape& shape, const TextureCueOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("TextureCue: " + why);
  if (!shape.IsValid(&why)) throw std::invalid_argument("TextureCue: shape: " + why);
  impl_ = std::make_unique<Impl>(shape, options);
}

TextureCue::~TextureCue() = default;

double TextureCue::LogTerm(const PersonFrame& frame, int view, const Hypothesis& hyp,
                           const std::vector<exemplar::EdgePoint>& /*outline*/) const {
  const Impl& m = *impl_;
  // One fused term per hypothesis, reported with the first view.
  if (view != 0) return 0.0;
  if (!m.has_classes && m.options.untrained_weight == 0) return 0.0;
  const int k = m.PersonAt(frame);
  if (k < 0) return 0.0;
  const PersonTexture& person = m.people[k];
  if (person.frames_learned < m.options.delay || person.frames_learned == 0) return 0.0;
  const std::shared_ptr<const ViewCache> views = m.Views(frame);
  if (views->views.empty()) return 0.0;
  double score = m.options.no_overlap_score;
  if (hyp.pose.IsFinite())
    score = m.EffectiveScore(
        person.model.Match(m.Sampler().Acquire(hyp.pose, views->views, person.wanted)));
  if (m.has_classes) return m.options.rho * m.LogPosterior(score);
  return -m.options.untrained_weight * score;
}

bool TextureCue::SetClasses(const exemplar::DensitySet& set) {
  const exemplar::Density* target = set.Find(kTargetDensity);
  const exemplar::Density* nontarget = set.Find(kNonTargetDensity);
  if (target == nullptr || nontarget == nullptr) return false;
  impl_->ratio = exemplar::MonotoneLogRatio(*target, *nontarget);
  impl_->prior_target = 0.5;
  const auto it = set.provenance().find(kPriorKey);
  if (it != set.provenance().end()) {
    const double p = std::atof(it->second.c_str());
    if (p > 0 && p < 1) impl_->prior_target = p;
  }
  impl_->has_classes = true;
  return true;
}

bool TextureCue::has_classes() const { return impl_->has_classes; }

void TextureCue::Learn(const PersonFrame& frame, const sq::UpperBodyPose& best_pose) {
  if (!best_pose.IsFinite())
    throw std::invalid_argument("TextureCue::Learn: best_pose is not finite");
  const std::shared_ptr<const ViewCache> views = impl_->Views(frame);
  if (views->views.empty()) {
    throw std::invalid_argument(
        "TextureCue::Learn: no view of frame " + std::to_string(frame.frame) +
        " has a colour crop (PersonView::colour; set preprocess.keep_colour_crop = true)");
  }
  Impl& m = *impl_;
  int k = m.PersonAt(frame);
  if (k < 0) {
    if (static_cast<int>(m.people.size()) < m.options.max_people) {
      m.people.emplace_back(m.options.model);
      k = static_cast<int>(m.people.size()) - 1;
    } else {
      k = static_cast<int>(std::min_element(m.people.begin(), m.people.end(),
                                            [](const PersonTexture& a, const PersonTexture& b) {
                                              return a.last_learned < b.last_learned;
                                            }) -
                           m.people.begin());
      m.people[k] = PersonTexture(m.options.model);
    }
  }
  PersonTexture& person = m.people[k];
  person.model.Update(m.Sampler().Acquire(best_pose, views->views));
  person.wanted = person.model.PresentMask();
  ++person.frames_learned;
  person.position = frame.foot_point.head<2>();
  person.last_learned = ++m.learn_calls;
  m.last_person = k;
}

int TextureCue::frames_learned() const {
  return impl_->last_person < 0 ? 0 : impl_->people[impl_->last_person].frames_learned;
}

int TextureCue::frames_learned(const PersonFrame& frame) const {
  const int k = impl_->PersonAt(frame);
  return k < 0 ? 0 : impl_->people[k].frames_learned;
}

bool TextureCue::active() const { return frames_learned() >= impl_->options.delay; }

bool TextureCue::active(const PersonFrame& frame) const {
  return frames_learned(frame) >= impl_->options.delay;
}

int TextureCue::num_people() const { return static_cast<int>(impl_->people.size()); }

void TextureCue::Reset() {
  impl_->people.clear();
  impl_->last_person = -1;
  impl_->learn_calls = 0;
}

void TextureCue::SetShape(const sq::BodyShape& shape) {
  std::string why;
  if (!shape.IsValid(&why)) throw std::invalid_argument("TextureCue::SetShape: shape: " + why);
  impl_->surface = std::make_shared<const adapt::TextureSurface>(shape, impl_->options.surface);
  impl_->samplers.clear();  // each sampler holds the surface it was made with
}

const TextureCueOptions& TextureCue::options() const { return impl_->options; }

const adapt::TextureModel& TextureCue::model() const {
  return impl_->last_person < 0 ? impl_->empty_model : impl_->people[impl_->last_person].model;
}

adapt::TextureMatch TextureCue::Match(const PersonFrame& frame,
                                      const sq::UpperBodyPose& pose) const {
  const int k = impl_->PersonAt(frame);
  const adapt::TextureModel& model = k < 0 ? impl_->empty_model : impl_->people[k].model;
  const std::shared_ptr<const ViewCache> views = impl_->Views(frame);
  return model.Match(impl_->Sampler().Acquire(pose, views->views, model.PresentMask()));
}

double TextureCue::LogPosterior(double score) const {
  if (!impl_->has_classes)
    throw std::logic_error("TextureCue::LogPosterior: no texture classes set");
  return impl_->LogPosterior(score);
}

// ---------------------------------------------------------------------------
// Training

bool TextureClassOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = "TextureClassOptions: " + m;
    return false;
  };
  if (!(std::isfinite(correct_distance) && correct_distance > 0))
    return fail("correct_distance must be > 0");
  if (nontarget_per_frame < 0 || target_per_frame < 0)
    return fail("samples per frame must be >= 0");
  if (min_frames_learned < 1) return fail("min_frames_learned must be >= 1");
  if (histogram_bins < 1) return fail("histogram_bins must be >= 1");
  std::string inner;
  if (!cue.IsValid(&inner)) return fail(inner);
  return true;
}

std::string TextureClassReport::ToString() const {
  std::ostringstream s;
  s << "texture classes: " << target << " target, " << nontarget << " non-target samples from "
    << frames_scored << " frames (mean score " << mean_target_score << " / " << mean_nontarget_score
    << "), p(+) " << prior_target << " from " << near_hypotheses << " of " << hypotheses
    << " hypotheses" << (fitted ? "" : "; not fitted");
  return s.str();
}

TextureClassReport TrainTextureClasses(
    const sq::BodyShape& shape, const std::vector<std::vector<TextureTrainingFrame>>& sequences,
    const TextureClassOptions& options, exemplar::DensitySet* set) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("TrainTextureClasses: " + why);
  if (set == nullptr) throw std::invalid_argument("TrainTextureClasses: set is null");
  if (!shape.IsValid(&why)) throw std::invalid_argument("TrainTextureClasses: shape: " + why);
  const TextureCueOptions& cue = options.cue;
  const auto surface = std::make_shared<const adapt::TextureSurface>(shape, cue.surface);
  adapt::TextureSampler sampler(surface);
  std::mt19937 rng(options.seed);
  TextureClassReport rep;
  std::vector<double> target, nontarget;

  for (std::size_t s = 0; s < sequences.size(); ++s) {
    adapt::TextureModel model(cue.model);
    int learned = 0;
    for (std::size_t f = 0; f < sequences[s].size(); ++f) {
      const TextureTrainingFrame& tf = sequences[s][f];
      if (tf.frame == nullptr) {
        throw std::invalid_argument("TrainTextureClasses: sequence " + std::to_string(s) +
                                    ", frame " + std::to_string(f) + ": frame is null");
      }
      if (!tf.truth.IsFinite()) {
        throw std::invalid_argument("TrainTextureClasses: sequence " + std::to_string(s) +
                                    ", frame " + std::to_string(f) + ": true pose is not finite");
      }
      const std::vector<adapt::ColourView> views = ColourViewsOf(*tf.frame, cue.colour_box);
      if (views.empty()) {
        throw std::invalid_argument(
            "TrainTextureClasses: sequence " + std::to_string(s) + ", frame " + std::to_string(f) +
            ": no view has a colour crop (set preprocess.keep_colour_crop = true)");
      }
      if (learned >= options.min_frames_learned) {
        const std::vector<std::uint8_t> wanted = model.PresentMask();
        // Samples with too few common texels are left out: they score
        // no_overlap_score whatever the classes.
        auto sample = [&](const sq::UpperBodyPose& pose, std::vector<double>* out) {
          const adapt::TextureMatch m = model.Match(sampler.Acquire(pose, views, wanted));
          if (m.common >= cue.min_common_texels && std::isfinite(m.score)) out->push_back(m.score);
        };
        if (options.truth_as_target) sample(tf.truth, &target);
        std::vector<const sq::UpperBodyPose*> near, far;
        for (const sq::UpperBodyPose& h : tf.hypotheses) {
          if (!h.IsFinite()) continue;
          ++rep.hypotheses;
          if (sq::PoseDistance(shape, h, tf.truth) < options.correct_distance) {
            ++rep.near_hypotheses;
            near.push_back(&h);
          } else {
            far.push_back(&h);
          }
        }
        std::shuffle(near.begin(), near.end(), rng);
        std::shuffle(far.begin(), far.end(), rng);
        if (static_cast<int>(near.size()) > options.target_per_frame)
          near.resize(options.target_per_frame);
        if (static_cast<int>(far.size()) > options.nontarget_per_frame)
          far.resize(options.nontarget_per_frame);
        for (const sq::UpperBodyPose* h : near) sample(*h, &target);
        for (const sq::UpperBodyPose* h : far) sample(*h, &nontarget);
        ++rep.frames_scored;
      }
      // Learned causally: the frame is scored before its own texture enters.
      model.Update(sampler.Acquire(tf.truth, views));
      ++learned;
    }
  }

  auto mean = [](const std::vector<double>& v) {
    double sum = 0;
    for (double x : v) sum += x;
    return v.empty() ? 0.0 : sum / static_cast<double>(v.size());
  };
  rep.target = static_cast<std::int64_t>(target.size());
  rep.nontarget = static_cast<std::int64_t>(nontarget.size());
  rep.mean_target_score = mean(target);
  rep.mean_nontarget_score = mean(nontarget);
  const double prior = rep.hypotheses > 0 ? static_cast<double>(rep.near_hypotheses) /
                                                static_cast<double>(rep.hypotheses)
                                          : 0.01;
  rep.prior_target = std::clamp(prior, 1e-3, 0.5);
  if (target.size() >= 10 && nontarget.size() >= 10) {
    set->Set(TextureCue::kTargetDensity, exemplar::FitDensity(target, options.histogram_bins));
    set->Set(TextureCue::kNonTargetDensity,
             exemplar::FitDensity(nontarget, options.histogram_bins));
    std::ostringstream p;
    p.precision(10);
    p << rep.prior_target;
    set->provenance()[TextureCue::kPriorKey] = p.str();
    rep.fitted = true;
  }
  return rep;
}

}  // namespace mvpose
