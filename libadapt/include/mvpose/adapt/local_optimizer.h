// Local pose optimisation of a hypothesis (method/mvpose.md §5, (M6)-(M8)):
// minimise E = E_s + mu E_p,pose over the upper-body pose with the
// stochastic meta-descent of method/adapt.md B5, the contour term evaluated
// on a fresh random third of the visible rim vertices in every iteration.
//
// Choices the method leaves open (method/mvpose.md open point 7):
// - The root position x is optimised together with the angles (a hypothesis
//   position comes from a triangulation that is off by centimetres, and the
//   contour constrains it well with >= 2 views); optimize_position = false
//   holds it fixed.
// - mu = 0.5 (mu_opt of method/adapt.md (S1b)); bounds: PoseBounds::TableA1().
// - theta_h is held fixed (zero step size).
// - Initial steps: 1 cm for the position and 2 degrees for the angles as
//   typical steps, turned into SMD step sizes with
//   StochasticMetaDescent::StepSizesForDisplacement on the full-rim gradient
//   at the start and an energy scale of 1 px: a typical step that changes
//   E by >= 1 px is taken at its typical size, smaller slopes get
//   proportionally smaller first steps (SMD then adapts them).
// - Stop after 80 iterations or at ||g|| < 1e-6 (g in px/m and px/rad).
// The angles are canonicalised (sq::UpperBodyPose::Canonicalize) at the end.
#pragma once

#include <cstdint>
#include <memory>
#include <numbers>
#include <span>
#include <string>
#include <vector>

#include "mvpose/adapt/contour_objective.h"
#include "mvpose/adapt/penalties.h"
#include "mvpose/adapt/smd.h"
#include "mvpose/sq/pose.h"

namespace mvpose::adapt {

struct LocalOptimizerOptions {
  double penalty_weight = 0.5;  // mu in (M6)
  PoseBounds bounds = PoseBounds::TableA1();
  SmdOptions smd;  // mu_g 0.05, lambda_g 0.6, 80 iterations
  // Fraction of the rim vertices per iteration (method/adapt.md B5: 1/3);
  // 1 makes the descent deterministic.
  double rim_fraction = kDefaultRimFraction;
  double position_step = 0.01;                        // metres
  double angle_step = 2.0 * std::numbers::pi / 180;  // radians
  // See StochasticMetaDescent::StepSizesForDisplacement (units of E: px).
  double step_energy_scale = 1.0;
  bool optimize_position = true;
  // Seed of the vertex subsampling (OptimizeMany adds the hypothesis index).
  std::uint32_t seed = 1;

  bool IsValid(std::string* why = nullptr) const;
};

struct LocalOptimizationResult {
  sq::UpperBodyPose pose;        // optimised, canonicalised
  double energy_before = 0;      // E = E_s + mu E_p at the input, all rim vertices
  double energy_after = 0;       // the same at the result
  double contour_before = 0;     // E_s alone (pixels of the DT)
  double contour_after = 0;
  int iterations = 0;
  double seconds = 0;            // wall-clock time of this optimisation
};

// Thread-safe: Optimize() may run concurrently on one instance (each call
// poses its own ray-casting scene).
class LocalOptimizer {
 public:
  // Throws std::invalid_argument for a null model or invalid options.
  explicit LocalOptimizer(std::shared_ptr<const ContourModel> model,
                          const LocalOptimizerOptions& options = {});
  // Builds the ContourModel (and its raycaster) for `shape`.
  explicit LocalOptimizer(const sq::BodyShape& shape, const LocalOptimizerOptions& options = {},
                          const ContourModelOptions& model_options = {});

  const ContourModel& model() const { return *model_; }
  const std::shared_ptr<const ContourModel>& shared_model() const { return model_; }
  const LocalOptimizerOptions& options() const { return options_; }

  // Optimises one hypothesis with the constructor's options (seed
  // options().seed) or with `options`. Throws std::invalid_argument for a
  // non-finite pose, invalid views or options.
  LocalOptimizationResult Optimize(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views) const;
  LocalOptimizationResult Optimize(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views,
                                   const LocalOptimizerOptions& options) const;
  // The same with a caller-owned objective (reused scene; it must share this
  // optimiser's model).
  LocalOptimizationResult Optimize(ContourObjective* objective, const sq::UpperBodyPose& pose,
                                   std::span<const DistanceMap> views,
                                   const LocalOptimizerOptions& options) const;

  // Optimises every pose in parallel (TBB; one objective per worker
  // thread); hypothesis i uses seed options().seed + i, so the results do
  // not depend on the scheduling. Results in input order.
  std::vector<LocalOptimizationResult> OptimizeMany(std::span<const sq::UpperBodyPose> poses,
                                                    std::span<const DistanceMap> views) const;

 private:
  std::shared_ptr<const ContourModel> model_;
  LocalOptimizerOptions options_;
};

}  // namespace mvpose::adapt
