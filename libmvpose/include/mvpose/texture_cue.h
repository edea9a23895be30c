// The texture cue of the rendering verifier (method/adapt.md §A): an
// on-line texture model of the tracked person (adapt::TextureModel), learned
// from the rank-1 pose of every frame, scores each hypothesis as
//   rho * log p_T(s+ | O)                                  (A5)
// with the texture posterior (A6) from learned target / non-target densities
// of the texture score (A4). Texture enters verification only (the
// rendering stage and the re-scoring after local optimisation).
//
// Choices the method leaves open (method/adapt.md E.2, E.3):
// - The score is fused over the views (one map per hypothesis from all
//   views, adapt/texture_model.h). RenderCue::LogTerm is called once per
//   view, so the cue returns the whole term for view 0 and 0 for the others.
// - Classes (E.3): the target class is the texture score of poses within
//   correct_distance (d_x, 10 cm) of the ground truth (the true pose
//   itself and cascade hypotheses), the non-target class that of cascade
//   hypotheses further away, each scored against a model learned causally
//   on the true poses of the earlier frames of the same scene
//   (TrainTextureClasses). p(+) is the fraction of near hypotheses.
// - A hypothesis with fewer than min_common_texels texels in common with the
//   model scores no_overlap_score (a value beyond the non-target class):
//   leaving it at 0 (the best possible log p_T) would reward hypotheses that
//   are outside every view's crop.
// - One model per person: a cue keeps up to max_people texture models, each
//   tied to the position (the blob's foot point, PersonFrame::foot_point,
//   on the ground) of the person it last learned from. Learn updates the
//   model nearest the frame's foot point (within association_distance; else
//   a new model, replacing the least recently updated one when full), and
//   LogTerm scores against the model nearest the frame's foot point (0 if
//   none is within association_distance). With one person this is the single
//   model of the method.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "mvpose/adapt/texture_model.h"
#include "mvpose/cascade.h"
#include "mvpose/exemplar/distributions.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"

namespace mvpose {

struct TextureCueOptions {
  // rho of (A5).
  double rho = 12.5;
  // Frames learned before the cue contributes (method/adapt.md A4: the
  // first 15 frames are shape only).
  int delay = 15;
  // The neighbourhood K of (A1), pixels of the scaled colour crop.
  int colour_box = adapt::kDefaultColourBox;
  adapt::TextureModelOptions model;
  adapt::TextureSurfaceOptions surface;
  // See the file comment.
  int min_common_texels = 20;
  double no_overlap_score = 100.0;
  // Without learned texture classes the term is -untrained_weight * score
  // (0 by default: the cue abstains until the classes are learned).
  double untrained_weight = 0.0;
  // Person models (see the file comment): horizontal distance (m) within
  // which a frame's foot point belongs to a model, and the number of models.
  double association_distance = 0.75;
  int max_people = 4;
  // Orientation from motion (an extension of A4, used by `mvpose run --mode
  // track`; orientation_speed = 0 turns it off, the method): a person and
  // the same person turned front to back fit the silhouettes alike, and a
  // texture learned from a turned trajectory keeps it turned. While the
  // torso moves at least orientation_speed metres per frame horizontally
  // over the last orientation_frames frames (its position does not depend
  // on the orientation), the texture is learned from the best state whose
  // front faces within orientation_max_angle_deg of that motion
  // (TexturePoseFacingMotion), and not at all in a frame without one;
  // otherwise from the best trajectory's state as in the method.
  double orientation_speed = 0.0;
  int orientation_frames = 10;
  double orientation_max_angle_deg = 60.0;

  bool IsValid(std::string* why = nullptr) const;
};

// The hypothesis to learn the texture from while the person moves by
// `motion` (horizontal torso displacement over the baseline, metres): the
// first, over `lists` in order, whose torso centre is within 0.3 m of
// `reference`'s and whose front is within max_angle_deg of `motion`
// (tracking::TransitionModel::FacingAngle); null if none. Locations must
// be filled (FillLocations). The motion is SequenceTracker::BestMotion.
const Hypothesis* TexturePoseFacingMotion(const std::vector<const std::vector<Hypothesis>*>& lists,
                                          const Hypothesis& reference, const Eigen::Vector3d& motion,
                                          double max_angle_deg);

// The normalised colour views (A1) of a frame's views that have a colour
// crop (PersonView::colour, 8-bit BGR over features.edges.roi at
// PersonView::scale): index = scale * pixel - edges.roi.tl(). Views without
// a crop are left out. Throws std::invalid_argument for a crop whose size
// is not that of edges.roi.
std::vector<adapt::ColourView> ColourViewsOf(const PersonFrame& frame,
                                             int colour_box = adapt::kDefaultColourBox);

class TextureCue : public RenderCue {
 public:
  // Names of the texture classes in a DensitySet and the provenance key of
  // the prior p(+) of (A6).
  static constexpr const char* kTargetDensity = "texture.target";
  static constexpr const char* kNonTargetDensity = "texture.nontarget";
  static constexpr const char* kPriorKey = "texture.prior_target";

  // Throws std::invalid_argument for an invalid shape or options.
  explicit TextureCue(const sq::BodyShape& shape, const TextureCueOptions& options = {});
  ~TextureCue() override;
  TextureCue(const TextureCue&) = delete;
  TextureCue& operator=(const TextureCue&) = delete;

  std::string name() const override { return "texture"; }

  // rho * log p_T (A5)/(A6) of hyp for view 0 (0 for other views); 0 while
  // frames_learned() < delay, when no view has a colour crop, and without
  // classes unless untrained_weight > 0. Thread-safe (each thread poses its
  // own ray-casting scene); must not run concurrently with Learn, Reset or
  // SetClasses.
  double LogTerm(const PersonFrame& frame, int view, const Hypothesis& hyp,
                 const std::vector<exemplar::EdgePoint>& outline) const override;

  // The texture classes (A6): kTargetDensity and kNonTargetDensity, and the
  // prior from the provenance entry kPriorKey (default 0.5). Returns false
  // (and keeps the current classes) if the set lacks either density.
  bool SetClasses(const exemplar::DensitySet& set);
  bool has_classes() const;

  // Acquires the map of `best_pose` (the current frame's pose of the rank-1
  // trajectory) in the frame's colour views and applies (A2)/(A3) to the
  // model of the person at frame.foot_point. Call once per frame and
  // person, between verifications. Throws std::invalid_argument if
  // no view of the frame has a colour crop (set preprocess.keep_colour_crop)
  // or the pose is not finite.
  void Learn(const PersonFrame& frame, const sq::UpperBodyPose& best_pose);
  // Frames learned by the model of the person at frame.foot_point (0 if
  // there is none); without a frame, by the model Learn updated last.
  int frames_learned() const;
  int frames_learned(const PersonFrame& frame) const;
  // frames_learned() >= delay (frames_learned(frame) >= delay).
  bool active() const;
  bool active(const PersonFrame& frame) const;
  // Person models so far.
  int num_people() const;
  // Forgets every learned texture (a new sequence); keeps the classes.
  void Reset();
  // Samples the surface of `shape` from now on (on-line shape adaptation).
  // The learned maps are kept: texels are indexed by the superquadric
  // surface parameters, which a shape change keeps. Not while scoring or
  // learning. Throws std::invalid_argument for an invalid shape.
  void SetShape(const sq::BodyShape& shape);

  const TextureCueOptions& options() const;
  // The model Learn updated last (an empty model before any Learn).
  const adapt::TextureModel& model() const;

  // The texture score (A4) of `pose` on `frame` against the model of the
  // person at frame.foot_point (whatever the delay); score is NaN without
  // common texels or without a model.
  adapt::TextureMatch Match(const PersonFrame& frame, const sq::UpperBodyPose& pose) const;
  // log p_T(s+ | O) (A6) of a texture score (score >= 0; NaN or too few
  // common texels are passed as no_overlap_score by the caller); requires
  // has_classes().
  double LogPosterior(double score) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// ---------------------------------------------------------------------------
// Learning the texture classes (A6) from scenes with ground truth.

struct TextureTrainingFrame {
  const PersonFrame* frame = nullptr;  // views with colour crops
  sq::UpperBodyPose truth;
  // Cascade hypotheses of the frame (e.g. the exemplar verifier's output),
  // split by d_x to the truth into near and far.
  std::vector<sq::UpperBodyPose> hypotheses;
};

struct TextureClassOptions {
  double correct_distance = 0.10;  // d_x (m) below which a hypothesis is a target sample
  int nontarget_per_frame = 60;    // at most, drawn at random
  int target_per_frame = 20;       // near hypotheses at most (the true pose counts extra)
  bool truth_as_target = true;     // score the true pose itself as a target sample
  // Frames learned on the true poses before a frame is scored.
  int min_frames_learned = 1;
  int histogram_bins = 50;
  std::uint32_t seed = 7;
  // The colour box, model, surface and no-overlap settings used (rho and
  // delay are not).
  TextureCueOptions cue;

  bool IsValid(std::string* why = nullptr) const;
};

struct TextureClassReport {
  std::int64_t target = 0, nontarget = 0;
  std::int64_t hypotheses = 0, near_hypotheses = 0;
  double prior_target = 0;  // near / all hypotheses, clamped to [1e-3, 0.5]
  double mean_target_score = 0, mean_nontarget_score = 0;
  int frames_scored = 0;
  bool fitted = false;  // false: fewer than 10 samples in a class, nothing set
  std::string ToString() const;
};

// For each sequence (one person's frames of one scene, in time order): a
// fresh texture model learns the true pose of every frame; from the
// (min_frames_learned + 1)-th frame on, before learning it, the frame's true
// pose and near hypotheses give target scores and far hypotheses non-target
// scores. Fits both densities (exemplar::FitDensity) and, if each class has
// at least 10 samples, stores them in *set as TextureCue::kTargetDensity /
// kNonTargetDensity with the prior under TextureCue::kPriorKey. Throws
// std::invalid_argument for invalid options, a null set or frame, or a
// frame without colour crops.
TextureClassReport TrainTextureClasses(
    const sq::BodyShape& shape, const std::vector<std::vector<TextureTrainingFrame>>& sequences,
    const TextureClassOptions& options, exemplar::DensitySet* set);

}  // namespace mvpose
