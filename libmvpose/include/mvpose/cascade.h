// The single-frame recogniser (method/mvpose.md §2-5): hypotheses from the
// exemplar tree in every view, then verification across views along
// epipolar lines, rendering-based verification, and local optimisation.
// Every stage scores, sorts, applies single-pass NMS and truncates.
//
// Each stage is a class behind a small interface, so that a user can
// replace one (docs/extending.md): a HypothesisGenerator turns the views of
// a person into scored 3D hypotheses; a Verifier re-scores and filters
// hypotheses; a RenderCue adds a likelihood term to the rendering verifier.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mvpose/exemplar/distributions.h"
#include "mvpose/exemplar/matcher.h"
#include "mvpose/exemplar/pose_selection.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/pose.h"
#include "mvpose/sq/raycaster.h"

namespace mvpose {

// One camera's view of one person, at the exemplar scale: scaled-image
// pixel p_s = scale * p (p an original pixel, Camera::Project).
struct PersonView {
  int camera_index = 0;
  const sq::Camera* camera = nullptr;  // the original (unscaled) camera
  double scale = 1.0;
  exemplar::ViewFeatures features;    // over the scaled roi
  cv::Mat colour;                     // optional scaled BGR crop over features.edges.roi (texture cues)

  // The world ray direction (unit) through a scaled-image pixel.
  Eigen::Vector3d RayThrough(double x_scaled, double y_scaled) const;
  // Scaled-image pixel of a world point; false behind the camera.
  bool ProjectScaled(const Eigen::Vector3d& X, Eigen::Vector2d* pixel) const;
};

// A 3D hypothesis: a world pose and the scores the stages gave it.
struct Hypothesis {
  sq::UpperBodyPose pose;  // world frame, root = torso centre
  std::uint64_t key = 0;   // pose-space key in the source view's exemplar frame (0 if off-grid)
  int source_view = -1;    // index into the person's views (-1: not from a view, e.g. a prediction)
  Eigen::Vector2d source_pixel = Eigen::Vector2d::Zero();  // scaled-image match location in the source view
  std::uint32_t leaf = 0;  // matched leaf (source view)
  // Current ranking score (log); each stage overwrites it and keeps its own below.
  double log_score = 0;
  double log_selection = 0;    // (E8) in the source view
  double log_exemplar = 0;     // (M1)
  double log_render = 0;       // (M4): log p((pi,x)+ | O)
  double log_likelihood = 0;   // (M5): log p(O | (pi,x)+), the HMM emission
  double log_cues = 0;         // the RenderCue terms (e.g. texture), part of log_score and of the emission
  std::vector<float> render_scores;  // O_c per view (rendering stage)
  bool optimised = false;
  int trajectory_rank = -1;  // tracking: rank (0 = best) of the trajectory the state was read from
  std::array<Eigen::Vector3d, sq::kNumLocations> locations{};  // filled by FillLocations
};

// Computes hyp->locations from hyp->pose.
void FillLocations(const sq::BodyShape& shape, Hypothesis* hyp);

// Sort by decreasing log_score, NMS by d_x (0 = none), truncate (0 = none).
void RankAndSuppress(std::vector<Hypothesis>* hyps, double nms_distance, int max_keep);

// Everything a stage may look at for one person in one frame.
struct PersonFrame {
  int frame = 0;
  std::vector<PersonView> views;
  const sq::BodyShape* shape = nullptr;
  const exemplar::ExemplarTree* tree = nullptr;
  const exemplar::PoseSpace* pose_space = nullptr;
  const exemplar::LeafDistanceTransforms* leaf_dts = nullptr;
  // Learned likelihoods; null = the documented fallbacks of each stage.
  const exemplar::MatchLikelihoods* match_likelihoods = nullptr;
  const exemplar::SelectionLikelihoods* selection_likelihoods = nullptr;
  const exemplar::DensitySet* render_likelihoods = nullptr;  // "render.target", "render.nontarget"
  const exemplar::MonotoneLogRatio* render_ratio = nullptr;  // their non-increasing log ratio
  double render_prior_target = 0.5;                          // p(+) of (M3)
  Eigen::Vector3d foot_point = Eigen::Vector3d::Zero();  // from the carved blob
  double torso_cut_height = 0.7;  // h_torso: image evidence exists only above it
};

class HypothesisGenerator {
 public:
  virtual ~HypothesisGenerator() = default;
  virtual std::string name() const = 0;
  virtual std::vector<Hypothesis> Generate(const PersonFrame& frame) = 0;
};

class Verifier {
 public:
  virtual ~Verifier() = default;
  virtual std::string name() const = 0;
  virtual void Verify(const PersonFrame& frame, std::vector<Hypothesis>* hyps) = 0;
};

// ---- Stage 1: tree matching + pose selection (exemplar.md §6-7) ----------
struct GeneratorOptions {
  exemplar::MatchOptions match;
  exemplar::SelectionOptions selection;  // u_PosSel, K_PosSel
};
class ExemplarHypothesisGenerator : public HypothesisGenerator {
 public:
  explicit ExemplarHypothesisGenerator(GeneratorOptions options) : options_(std::move(options)) {}
  std::string name() const override { return "exemplar matching + pose selection"; }
  std::vector<Hypothesis> Generate(const PersonFrame& frame) override;
  // Per view: leaf matches and their statistics of the last call.
  const std::vector<exemplar::MatchStats>& last_stats() const { return stats_; }
  // Pose selection over all views of the last call.
  const exemplar::SelectionStats& last_selection_stats() const { return selection_stats_; }

 private:
  GeneratorOptions options_;
  std::vector<exemplar::MatchStats> stats_;
  exemplar::SelectionStats selection_stats_;
};

// ---- Stage 2: exemplar-based verification across views (mvpose.md §3) ----
struct ExemplarVerifierOptions {
  double nms_distance = 0.0175;  // u_PosVerEx (m)
  int max_keep = 2000;           // K_PosVerEx
  // Pairwise triangulated torso centres further apart than this reject the
  // hypothesis (mvpose.md open point 5: not given).
  double consistency_distance = 0.25;
  // Depth range searched along the source ray (m).
  double min_depth = 0.5, max_depth = 30.0;
  // Torso-centre height band accepted for a triangulated position (m).
  double min_torso_height = 0.6, max_torso_height = 2.0;
  // The torso centre lies within this horizontal distance (m) of the
  // vertical through the carved blob's foot point: the source ray is
  // clipped to that cylinder (the 3D form of "foreground support", the
  // carving volume of the person) and triangulated positions outside it
  // are rejected. 0 = no clipping; ignored without a blob.
  double blob_radius = 0.5;
  float crop_pixels = 10.f;
  // Hypotheses entering the stage at most (the generator's K_PosSel).
  int max_input = 30000;
};
// Epipolar searches of one Verify call: (hypothesis, other view) pairs, the
// distinct (view, leaf, pixel segment) searches done for them, and in those
// the foreground pixels walked (forward term each) and those that needed
// the full d_bi.
struct EpipolarSearchStats {
  std::int64_t searches = 0;
  std::int64_t distinct = 0;
  std::int64_t pixels = 0;
  std::int64_t scored = 0;
  EpipolarSearchStats& operator+=(const EpipolarSearchStats& o) {
    searches += o.searches;
    distinct += o.distinct;
    pixels += o.pixels;
    scored += o.scored;
    return *this;
  }
};

class ExemplarVerifier : public Verifier {
 public:
  explicit ExemplarVerifier(ExemplarVerifierOptions options) : options_(options) {}
  std::string name() const override { return "exemplar-based verification"; }
  void Verify(const PersonFrame& frame, std::vector<Hypothesis>* hyps) override;
  const EpipolarSearchStats& last_search_stats() const { return search_stats_; }

 private:
  ExemplarVerifierOptions options_;
  EpipolarSearchStats search_stats_;
};

// ---- Stage 3: rendering-based verification (mvpose.md §4) ----------------
// An extra likelihood term of the rendering verifier: returns log p for
// hypothesis `hyp` rendered in view `v` (silhouette `outline` in scaled
// pixels), added to the log of (M4) for ranking.
class RenderCue {
 public:
  virtual ~RenderCue() = default;
  virtual std::string name() const = 0;
  virtual double LogTerm(const PersonFrame& frame, int view, const Hypothesis& hyp,
                         const std::vector<exemplar::EdgePoint>& outline) const = 0;
};

struct RenderVerifierOptions {
  int max_keep = 800;  // K_PosVerRdr (no NMS)
  // (M5) with the learned target density held at its maximum for scores
  // below its mode, so that a better fit than the typical training target
  // is never less likely (docs/local-optimisation.md); false = the density
  // as learned.
  bool monotone_likelihood = false;
  // Rank by (M4) times the hypothesis's exemplar-based posterior (M1)
  // instead of (M4) alone (the method). The silhouette outline cannot tell
  // apart poses with the same outline and other inner edges, the exemplar
  // edges can; it improves the single-frame rank 1 but made tracking follow
  // the turned pose on held-out scenes, so it is off by default
  // (docs/local-optimisation.md §2). Hypotheses without (M1)
  // (log_exemplar = 0, e.g. predictions) are ranked by (M4).
  bool exemplar_evidence = false;
  float crop_pixels = 10.f;
  double mesh_spacing = 0.01;
};
class RenderVerifier : public Verifier {
 public:
  RenderVerifier(RenderVerifierOptions options, const sq::BodyShape& shape);
  ~RenderVerifier() override;
  std::string name() const override { return "rendering-based verification"; }
  // Score, then rank and keep the best max_keep.
  void Verify(const PersonFrame& frame, std::vector<Hypothesis>* hyps) override;
  // Fills render_scores, log_render, log_likelihood and log_score (log_render
  // plus the cues) of every hypothesis, in place and in order (no ranking):
  // for callers that weigh given poses, e.g. a particle filter.
  void Score(const PersonFrame& frame, std::vector<Hypothesis>* hyps) const;
  void AddCue(std::shared_ptr<const RenderCue> cue) { cues_.push_back(std::move(cue)); }
  // Renders with `shape` from now on (the cues are kept). Not while
  // scoring.
  void SetShape(const sq::BodyShape& shape);

  // O_c of one hypothesis in every view (bi-directional chamfer of the
  // perspective silhouette outline); also the outlines if asked.
  std::vector<float> Scores(const PersonFrame& frame, const sq::UpperBodyPose& pose,
                            std::vector<std::vector<exemplar::EdgePoint>>* outlines = nullptr) const;
  // Fills log_render (M4) and log_likelihood (M5) from scores (with
  // monotone_likelihood: the target density held at its mode below it).
  static void ScoreFromViews(const PersonFrame& frame, const std::vector<float>& scores, Hypothesis* hyp,
                             bool monotone_likelihood = false);
  // Names of the verification classes in a DensitySet, and the provenance
  // key of the prior p(+).
  static constexpr const char* kTargetDensity = "render.target";
  static constexpr const char* kNonTargetDensity = "render.nontarget";
  static constexpr const char* kPriorKey = "render.prior_target";

 private:
  RenderVerifierOptions options_;
  std::unique_ptr<sq::Raycaster> raycaster_;
  std::vector<std::shared_ptr<const RenderCue>> cues_;
};

// The perspective view of a PersonView's scaled image (K scaled by
// `scale`, p_s = scale * p exactly).
sq::View ScaledView(const PersonView& view);

// Silhouette outline of a posed scene within `roi` of a scaled view, each
// point with the orientation bin of the silhouette gradient (the scene-edge
// convention), points below image row `cut_row` dropped (the legs below
// h_torso carry no evidence). Coordinates: scaled-image pixels.
std::vector<exemplar::EdgePoint> RenderOutline(const sq::Raycaster::Scene& scene, const sq::View& view,
                                               const cv::Rect& roi, int cut_row, int orientation_bins);

}  // namespace mvpose
