// Batch shape + pose adaptation (method/adapt.md B4-B6): minimise E_obj
// (shape_objective.h) over q = (q_shape, pi_1..pi_F) from an initial shape
// and the frames' initial poses.
//
// kSmd (the method, B5): stochastic meta-descent (StochasticMetaDescent,
// (S11)-(S12)), alternating blocks of block_iterations shape-only and
// pose-only iterations (shape first), each iteration re-linearised at the
// current q on a fresh random vertex_fraction of the rim and texture
// vertices, with D_vertex going from spacing_coarse to spacing_fine in
// spacing_levels equal steps (the iteration budget split evenly).
// Choices the method leaves open (method/adapt.md E.10, E.11):
// - max_iterations counts single SMD iterations over all blocks and
//   levels (250).
// - Stop a level when a shape block and the pose block after it (or vice
//   versa) both end converged: ||g|| < gradient_tolerance, or
//   max_{k <= step_window} ||q_i - q_{i-k}|| < step_tolerance (K = 5,
//   eps = 1e-4 in q units).
// - Initial step sizes: typical steps of 5 mm (half-extents), 0.02
//   (squareness, tapering), 1 cm (root position) and 2 degrees (angles),
//   turned into SMD step sizes by StochasticMetaDescent::
//   StepSizesForDisplacement on the first gradient with an energy scale of
//   0.5 px; carried over between blocks and levels; v restarts at 0 with
//   each block.
// - theta_h is held fixed; every other pose parameter (the root position
//   included) is optimised.
// - The gradients hold the vertex (u, v), rim and visibility sets of the
//   linearisation fixed (E.11). The rim, texture and random vertex subsets
//   are re-drawn every iteration; the equal-distance samples (and the
//   visibility raycaster) are re-built whenever a shape parameter has moved
//   by more than objective.resample_tolerance = 2 mm (0.002 for e, t) since
//   the last sampling. In between, the frozen (u, v) samples move with the
//   shape (they stay exactly on the surface; only their spacing drifts by
//   millimetres). This saves ~30 % of the time at no measurable cost in
//   accuracy (synthetic 8-frame test: 1.21 vs 1.22 cm); 0 re-samples at
//   every change.
// - After each step the shape is clamped to a hard box inside which it is
//   a valid body (a >= 5 mm, e in [0.05, 1.9], |t| <= 0.95); the soft boxes
//   of the penalty lie inside it.
//
// kLbfgs (baseline i): NLopt L-BFGS (NLOPT_LD_LBFGS) on the same E_obj,
// re-linearised on all vertices at every evaluation, the same spacing
// levels, max_iterations evaluations in all, the hard box as bounds.
//
// kSimplex (baseline ii, after Balan & Black 2008): NLopt Nelder-Mead
// (NLOPT_LN_NELDERMEAD) on a non-differentiable silhouette cost plus
// mu E_p, over simplex_max_evaluations evaluations (each one re-meshes the
// body). AdaptShape has only the scene-edge distance maps, so its cost is
// the chamfer of the ray-cast model silhouette outline against the scene
// edges (the mean DT value over the outline pixels, averaged over the
// frames and views); AdaptShapeSimplex takes the scene silhouettes and uses
// the Balan & Black overlap cost 1/2 (|M \ S| / |M| + |S \ M| / |S|) of the
// model silhouette M and the scene silhouette S instead.
//
// objective_before / objective_after are E_obj at spacing_fine on all
// vertices (deterministic), for every optimiser.
#pragma once

#include <cstdint>
#include <numbers>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "mvpose/adapt/adaptation_frame.h"
#include "mvpose/adapt/shape_objective.h"
#include "mvpose/adapt/smd.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"

namespace mvpose::adapt {

enum class ShapeOptimizer { kSmd, kLbfgs, kSimplex };

// "smd", "lbfgs", "simplex".
std::string_view Name(ShapeOptimizer optimizer);
// The inverse of Name(); throws std::invalid_argument naming the text and
// the accepted names.
ShapeOptimizer ParseShapeOptimizer(std::string_view text);

struct ShapeAdaptationOptions {
  ShapeOptimizer optimizer = ShapeOptimizer::kSmd;
  double lambda_texture = 0.003;  // lambda (S1b)
  double mu_penalty = 0.5;        // mu (S1b)
  int block_iterations = 20;      // niterLocal
  int max_iterations = 250;       // niterGlobal
  double spacing_coarse = 0.06;   // D_vertex, metres
  double spacing_fine = 0.02;
  int spacing_levels = 3;  // 6, 4, 2 cm
  double vertex_fraction = 1.0 / 3.0;
  double gradient_tolerance = 1e-6;
  double step_tolerance = 1e-4;
  int step_window = 5;
  std::uint32_t seed = 1;
  // Worker threads (TBB, over the frames); 0 = TBB's default.
  int threads = 0;

  // SMD (mu_g, lambda_g, clamp; its max_iterations and gradient_tolerance
  // are set from the fields above).
  SmdOptions smd;
  double extent_step = 0.005;  // typical step of a1..a3, metres
  double form_step = 0.02;     // e1, e2, tx, ty
  double position_step = 0.01;
  double angle_step = 2.0 * std::numbers::pi / 180;
  double step_energy_scale = 0.5;  // px

  // Nelder-Mead: evaluation cap and initial simplex steps (the typical
  // steps above times simplex_step_factor).
  int simplex_max_evaluations = 2000;
  double simplex_step_factor = 2.0;

  // Bounds, prior, rim and visibility settings of E_obj (its
  // vertex_spacing, texture_weight and penalty_weight are overwritten from
  // the fields above). resample_tolerance defaults to 2 mm here (see the
  // file comment).
  ShapeObjectiveOptions objective = [] {
    ShapeObjectiveOptions o;
    o.resample_tolerance = 0.002;
    return o;
  }();

  bool IsValid(std::string* why = nullptr) const;
};

struct ShapeAdaptationResult {
  sq::BodyShape shape;
  std::vector<sq::FullBodyPose> poses;  // one per frame, in input order
  double objective_before = 0;          // E_obj at spacing_fine, all vertices
  double objective_after = 0;
  ShapeObjectiveTerms terms_before, terms_after;
  // kSimplex: its own silhouette cost (+ mu E_p) at the start and the end.
  double baseline_cost_before = 0;
  double baseline_cost_after = 0;
  int iterations = 0;         // SMD iterations / NLopt evaluations
  double seconds = 0;         // wall-clock
  double cpu_seconds = 0;     // process CPU time (all threads) during the call
  std::vector<double> trace;  // objective value per iteration / evaluation
  bool converged = false;     // SMD: the last level stopped by a tolerance
};

// Throws std::invalid_argument for invalid options, an invalid initial
// shape, or frames ShapeObjective rejects; std::runtime_error if NLopt
// fails to run.
ShapeAdaptationResult AdaptShape(const sq::BodyShape& initial,
                                 const std::vector<AdaptationFrame>& frames,
                                 const ShapeAdaptationOptions& options);

// The Balan & Black baseline with scene silhouettes: silhouettes[i][c] is
// the person's silhouette (CV_8UC1, non-zero = person, the size of camera
// c's image) in view c of frame i. options.optimizer is ignored. Throws
// std::invalid_argument if the silhouettes do not match the frames.
ShapeAdaptationResult AdaptShapeSimplex(const sq::BodyShape& initial,
                                        const std::vector<AdaptationFrame>& frames,
                                        const std::vector<std::vector<cv::Mat1b>>& silhouettes,
                                        const ShapeAdaptationOptions& options);

}  // namespace mvpose::adapt
