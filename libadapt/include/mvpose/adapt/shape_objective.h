// The batch shape + pose objective of the shape adaptation (method/adapt.md
// B4, (S1b)-(S10)) over F frames x C views:
//   E_obj = E_s + lambda E_t + mu E_p  (+ w_o E_o, an extension)
// on the parameter vector
//   q = (q_shape (63, sq::BodyShape::AsVector() order), pi_1, ..., pi_F (25 each)).
//
// - E_s (S2): the mean over the (frame, view) pairs of the mean bilinear
//   scene-edge DT value at the projected visible rim vertices (as
//   ContourObjective, whose rim sets are reused). Gradient: (S4) for the
//   poses, (S5) for the shape, by the product rule through the joint offsets
//   (sq::PrimitiveCentreJacobianWrtShape) and the primitive surface point
//   (sq::SurfacePointJacobianWrtParams).
// - E_t (S7): over the vertices seen (facing the camera, see
//   texture_min_cos; unoccluded; inside the colour grid) by at least one (frame, view) pair with a
//   colour image, the sum over the 3 channels of the variance of the bilinear colour samples over
//   those pairs, averaged over the vertices; gradient (S8). Views with an empty colour image do not
//   take part. The colour scale is the caller's (0..255 fits lambda = 0.003, method/adapt.md E.7);
//   a vertex seen once contributes 0. With lambda = 0, E_t is skipped (reported 0).
// - E_p (S9): sum over frames of PosePenalty (Table A.1 boxes) plus the
//   anthropometric ShapePenalty.
// - E_o (an extension, weight outline_weight, default 1; 0 = off, the method): the
//   reverse direction of E_s. Over the (frame, view) pairs whose view has
//   an outline (AdaptationView::outline, the person's silhouette outline),
//   the mean over the outline points of the DT-pixel distance to the
//   nearest projected rim vertex of that pair, truncated at the map's
//   truncation (a pair without rim vertices: the truncation). E_s alone
//   lets a limb shorter than the person's lie along the person's own limb
//   edges at little cost; E_o charges for the outline the model leaves
//   uncovered. Gradient: through each outline point's nearest rim vertex
//   (piecewise: exact where the nearest vertex does not change).
//
// Linearisation (method/adapt.md E.11): the vertices are equal-distance
// samples (Q12) at spacing D_vertex of the shape at which the objective was
// last linearised (Linearize), and the rim sets and texture visibility sets
// are those found at that shape and poses. Evaluate() moves these frozen
// (u, v) samples with q, so its gradient is exact for the frozen sets and
// central differences of Evaluate() match it. Re-linearise after every step
// (the vertex count changes with the shape).
//
// Units: metres and radians; E_s in DT pixels, E_t in squared colour units,
// E_p dimensionless.
#pragma once

#include <cstdint>
#include <memory>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mvpose/adapt/adaptation_frame.h"
#include "mvpose/adapt/anthropometry.h"
#include "mvpose/adapt/contour_objective.h"
#include "mvpose/adapt/penalties.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"

namespace mvpose::adapt {

inline constexpr int kShapeDim = sq::BodyShape::kNumParams;  // 63

// 63 + 25 F.
inline constexpr int ShapeAdaptationDim(int num_frames) {
  return kShapeDim + sq::kFullBodyPoseDim * num_frames;
}
// q from a shape and F poses.
Eigen::VectorXd PackShapeAndPoses(const sq::BodyShape& shape,
                                  std::span<const sq::FullBodyPose> poses);
// The shape vector and the poses of q (size 63 + 25 F; std::invalid_argument
// otherwise). The shape vector is not validated.
void UnpackShapeAndPoses(const Eigen::VectorXd& q, sq::BodyShape::Vector* shape,
                         std::vector<sq::FullBodyPose>* poses);

struct ShapeObjectiveOptions {
  // D_vertex (metres) of the vertex samples (method/adapt.md: 6 -> 2 cm).
  double vertex_spacing = 0.06;
  double texture_weight = 0.003;  // lambda (S1b)
  double penalty_weight = 0.5;    // mu (S1b)
  // Weight of E_o (an extension; 0 = the method). 1 makes E_s + E_o a
  // symmetric chamfer distance between the rim and the person's edges and
  // outline; from recovered poses of six held-out scenes it lowered the
  // shape error after the fit from 5.52 to 4.43 cm (generic 6.14;
  // docs/adaptation.md §7).
  double outline_weight = 1;
  PoseBounds pose_bounds = PoseBounds::TableA1();
  ShapePrior shape_prior = ShapePrior::AnsurIIMale();
  // Rim choice and visibility test of the rim and texture vertices
  // (vertex_spacing and full_body are set from this struct). The
  // raycaster of the visibility test is rebuilt with each re-sampled shape;
  // a 2 cm mesh is accurate to ~1 mm on the limbs (well inside the 5 mm
  // visibility tolerance) and several times cheaper to build than 1 cm.
  ContourModelOptions contour = [] {
    ContourModelOptions o;
    o.raycaster_mesh_spacing = 0.02;
    return o;
  }();
  // A vertex counts as seen by a view for E_t only if the cosine between
  // its normal and the direction to the camera is at least this: near the
  // occluding contour a colour sample mixes body and background and the
  // surface is strongly foreshortened (method/adapt.md E.7 leaves the
  // visibility test open). 0 = every front-facing vertex.
  double texture_min_cos = 0.5;
  // Re-use the current vertex samples (and raycaster) in Linearize() while
  // no shape parameter has moved by more than this since they were built
  // (0: re-sample on every change of the shape). The rim and texture sets
  // are always re-computed.
  double resample_tolerance = 0;

  bool IsValid(std::string* why = nullptr) const;
};

// The value of E_obj and its terms.
struct ShapeObjectiveTerms {
  double contour = 0;        // E_s (DT pixels)
  double outline = 0;        // E_o (DT pixels; 0 unless outline_weight > 0)
  double texture = 0;        // E_t
  double pose_penalty = 0;   // sum over frames of PosePenalty
  double shape_penalty = 0;  // ShapePenalty
  double total = 0;          // E_s + w_o E_o + lambda E_t + mu (pose_penalty + shape_penalty)
  int rim_vertices = 0;      // over all (frame, view) pairs
  int texture_vertices = 0;  // vertices in E_t
};

// Not thread-safe (Linearize poses ray-casting scenes); Evaluate() is const
// and parallelises over the frames internally (TBB).
class ShapeObjective {
 public:
  // The frames (and the cameras their DistanceMaps point to) must outlive
  // the objective. Throws std::invalid_argument for no frames, frames with
  // different numbers of views, invalid distance maps, a colour image of
  // another type than CV_32FC3, or invalid options.
  ShapeObjective(std::span<const AdaptationFrame> frames,
                 const ShapeObjectiveOptions& options = {});
  ~ShapeObjective();
  ShapeObjective(ShapeObjective&&) noexcept;
  ShapeObjective& operator=(ShapeObjective&&) noexcept;

  int num_frames() const;
  int num_views() const;
  int dim() const { return ShapeAdaptationDim(num_frames()); }
  const ShapeObjectiveOptions& options() const;
  // Changes D_vertex; takes effect at the next Linearize().
  void set_vertex_spacing(double spacing);
  // True if some view has a colour image (E_t is computed).
  bool has_texture() const;

  // The initial q: the given shape and the frames' poses.
  Eigen::VectorXd InitialParameters(const sq::BodyShape& shape) const;

  // Freezes the vertex samples (re-sampled at the shape of q unless within
  // resample_tolerance of the current ones), the rim sets at each frame's
  // pose and the texture visibility sets. With `rng`, a random
  // ceil(fraction n) of each view's rim vertices and of the texture
  // vertices is kept (method/adapt.md B5: a third per iteration). Throws
  // std::invalid_argument for a q of the wrong size, an invalid shape, a
  // non-finite pose or a fraction outside (0, 1].
  void Linearize(const Eigen::VectorXd& q, std::mt19937* rng = nullptr, double fraction = 1.0);
  bool IsLinearized() const;
  // The shape whose (u, v) samples are frozen.
  const sq::BodyShape& SampledShape() const;

  // Which blocks of the gradient Evaluate() computes (the others are set
  // to 0): block-wise descent needs only one, and the shape block is the
  // expensive one (d zeta / d s per vertex).
  enum class GradientBlocks { kAll, kShapeOnly, kPosesOnly };

  // E_obj at q on the frozen sets, and its gradient (size dim()). Throws
  // std::logic_error before the first Linearize(), std::invalid_argument for
  // a q of the wrong size, an invalid shape or a non-finite pose.
  double Evaluate(const Eigen::VectorXd& q, Eigen::VectorXd* gradient = nullptr,
                  ShapeObjectiveTerms* terms = nullptr,
                  GradientBlocks blocks = GradientBlocks::kAll) const;

  // Linearize(q) on all vertices, re-sampled at q's shape whatever the
  // resample_tolerance, then Evaluate(q): the deterministic value used for
  // reports.
  double EvaluateFull(const Eigen::VectorXd& q, ShapeObjectiveTerms* terms = nullptr);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvpose::adapt
