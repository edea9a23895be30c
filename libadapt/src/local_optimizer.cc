#include "mvpose/adapt/local_optimizer.h"

#include <chrono>
#include <cmath>
#include <random>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;
using Vector17 = Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>;

}  // namespace

bool LocalOptimizerOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (!(std::isfinite(penalty_weight) && penalty_weight >= 0)) return fail("penalty_weight must be >= 0");
  std::string sub;
  if (!bounds.IsValid(&sub)) return fail("bounds: " + sub);
  if (!smd.IsValid(&sub)) return fail("smd: " + sub);
  if (!(rim_fraction > 0 && rim_fraction <= 1)) return fail("rim_fraction must be in (0, 1]");
  if (!(std::isfinite(position_step) && position_step >= 0)) return fail("position_step must be >= 0");
  if (!(std::isfinite(angle_step) && angle_step >= 0)) return fail("angle_step must be >= 0");
  if (!(std::isfinite(step_energy_scale) && step_energy_scale > 0)) {
    return fail("step_energy_scale must be > 0");
  }
  return true;
}

LocalOptimizer::LocalOptimizer(std::shared_ptr<const ContourModel> model,
                               const LocalOptimizerOptions& options)
    : model_(std::move(model)), options_(options) {
  if (model_ == nullptr) throw std::invalid_argument("LocalOptimizer: model is null");
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("LocalOptimizer: options: " + why);
}

LocalOptimizer::LocalOptimizer(const sq::BodyShape& shape, const LocalOptimizerOptions& options,
                               const ContourModelOptions& model_options)
    : LocalOptimizer(std::make_shared<const ContourModel>(shape, model_options), options) {}

LocalOptimizationResult LocalOptimizer::Optimize(const sq::UpperBodyPose& pose,
                                                 std::span<const DistanceMap> views) const {
  return Optimize(pose, views, options_);
}

LocalOptimizationResult LocalOptimizer::Optimize(const sq::UpperBodyPose& pose,
                                                 std::span<const DistanceMap> views,
                                                 const LocalOptimizerOptions& options) const {
  ContourObjective objective(model_);
  return Optimize(&objective, pose, views, options);
}

LocalOptimizationResult LocalOptimizer::Optimize(ContourObjective* objective,
                                                 const sq::UpperBodyPose& pose,
                                                 std::span<const DistanceMap> views,
                                                 const LocalOptimizerOptions& options) const {
  const auto t0 = std::chrono::steady_clock::now();
  if (objective == nullptr || objective->shared_model() != model_) {
    throw std::invalid_argument("LocalOptimizer::Optimize: the objective must share the optimiser's model");
  }
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("LocalOptimizer::Optimize: options: " + why);
  if (!pose.IsFinite()) throw std::invalid_argument("LocalOptimizer::Optimize: pose is not finite");

  const double mu = options.penalty_weight;
  // (M6) on the full rim set, for the reported energies and the step scale.
  auto full_energy = [&](const sq::UpperBodyPose& p, double* contour, Vector17* gradient) {
    Vector17 g_s, g_p;
    *contour = objective->Evaluate(p, views, gradient != nullptr ? &g_s : nullptr);
    const double e_p = PosePenalty(options.bounds, p, gradient != nullptr ? &g_p : nullptr);
    if (gradient != nullptr) *gradient = g_s + mu * g_p;
    return *contour + mu * e_p;
  };

  LocalOptimizationResult result;
  Vector17 g0;
  result.energy_before = full_energy(pose, &result.contour_before, &g0);

  // Parameters held fixed get a zero step (and a zero gradient, so that they
  // do not count in ||g||).
  Vector17 free_mask = Vector17::Ones();
  free_mask[pi::kHeadTheta] = 0;
  if (!options.optimize_position) free_mask.head<3>().setZero();
  Vector17 displacement;
  displacement.head<3>().setConstant(options.position_step);
  displacement.tail<sq::kUpperBodyPoseDim - 3>().setConstant(options.angle_step);
  displacement = displacement.cwiseProduct(free_mask);
  const Eigen::VectorXd a0 = StochasticMetaDescent::StepSizesForDisplacement(
      displacement, g0.cwiseProduct(free_mask), options.step_energy_scale);

  std::mt19937 rng(options.seed);
  const bool stochastic = options.rim_fraction < 1;
  auto gradient_fn = [&](const Eigen::VectorXd& x, Eigen::VectorXd* gradient) {
    const sq::UpperBodyPose p{Vector17(x)};
    Vector17 g_s, g_p;
    // A fresh rim (and random subset) at the current pose every iteration.
    const double e_s = objective->Evaluate(p, views, &g_s, stochastic ? &rng : nullptr,
                                           options.rim_fraction);
    const double e_p = PosePenalty(options.bounds, p, &g_p);
    *gradient = (g_s + mu * g_p).cwiseProduct(free_mask);
    return e_s + mu * e_p;
  };
  const StochasticMetaDescent smd(options.smd);
  const StochasticMetaDescent::Result r = smd.Minimize(gradient_fn, pose.vector(), a0);

  result.pose = sq::UpperBodyPose(Vector17(r.x));
  result.pose.Canonicalize();
  result.iterations = r.iterations;
  result.energy_after = full_energy(result.pose, &result.contour_after, nullptr);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

std::vector<LocalOptimizationResult> LocalOptimizer::OptimizeMany(std::span<const sq::UpperBodyPose> poses,
                                                                  std::span<const DistanceMap> views) const {
  std::vector<LocalOptimizationResult> results(poses.size());
  tbb::enumerable_thread_specific<std::unique_ptr<ContourObjective>> objectives;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, poses.size()),
                    [&](const tbb::blocked_range<std::size_t>& range) {
                      std::unique_ptr<ContourObjective>& objective = objectives.local();
                      if (objective == nullptr) objective = std::make_unique<ContourObjective>(model_);
                      for (std::size_t i = range.begin(); i != range.end(); ++i) {
                        LocalOptimizerOptions o = options_;
                        o.seed = options_.seed + static_cast<std::uint32_t>(i);
                        results[i] = Optimize(objective.get(), poses[i], views, o);
                      }
                    });
  return results;
}

}  // namespace mvpose::adapt
