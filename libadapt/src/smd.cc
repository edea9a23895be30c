#include "mvpose/adapt/smd.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace mvpose::adapt {

bool SmdOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (!(std::isfinite(mu_g) && mu_g >= 0)) return fail("mu_g must be finite and >= 0");
  if (!(lambda_g >= 0 && lambda_g <= 1)) return fail("lambda_g must be in [0, 1]");
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  if (!(gradient_tolerance >= 0)) return fail("gradient_tolerance must be >= 0");
  if (!(max_log_step_change > 0)) return fail("max_log_step_change must be > 0");
  return true;
}

StochasticMetaDescent::StochasticMetaDescent(const SmdOptions& options) : options_(options) {
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("StochasticMetaDescent: options: " + why);
}

StochasticMetaDescent::Result StochasticMetaDescent::Minimize(const GradientFunction& f,
                                                              const Vector& x0,
                                                              const Vector& initial_step_sizes,
                                                              const IterationCallback& callback) const {
  if (!f) throw std::invalid_argument("StochasticMetaDescent::Minimize: empty gradient function");
  if (initial_step_sizes.size() != x0.size()) {
    throw std::invalid_argument("StochasticMetaDescent::Minimize: initial_step_sizes has size " +
                                std::to_string(initial_step_sizes.size()) + ", expected " +
                                std::to_string(x0.size()));
  }
  for (int k = 0; k < initial_step_sizes.size(); ++k) {
    if (!(std::isfinite(initial_step_sizes[k]) && initial_step_sizes[k] >= 0)) {
      throw std::invalid_argument("StochasticMetaDescent::Minimize: initial_step_sizes[" +
                                  std::to_string(k) + "] must be finite and >= 0");
    }
  }
  const int n = static_cast<int>(x0.size());
  const double mu = options_.mu_g;
  const double lambda = options_.lambda_g;
  const double clamp = options_.max_log_step_change;

  Result r;
  r.x = x0;
  Vector a = initial_step_sizes;
  Vector v = Vector::Zero(n);
  Vector g(n);
  while (r.iterations < options_.max_iterations) {
    g.setZero(n);
    r.last_value = f(r.x, &g);
    ++r.evaluations;
    if (g.size() != n || !g.allFinite()) {
      throw std::runtime_error("StochasticMetaDescent::Minimize: the gradient callback returned " +
                               std::string(g.size() != n ? "a gradient of the wrong size"
                                                         : "a non-finite gradient"));
    }
    r.last_gradient_norm = g.norm();
    if (r.last_gradient_norm < options_.gradient_tolerance) {
      r.converged = true;
      break;
    }
    // method/adapt.md (S12): adapt the step sizes from the agreement of the
    // new gradient with the recent steps (not before the first step: v = 0).
    if (r.iterations > 0) {
      for (int k = 0; k < n; ++k) a[k] *= std::exp(std::clamp(mu * g[k] * v[k], -clamp, clamp));
    }
    // (S11)
    r.x -= a.cwiseProduct(g);
    // (S12)
    v = lambda * v + a.cwiseProduct(g - lambda * v);
    ++r.iterations;
    if (callback && !callback(r.iterations, &r.x)) break;
  }
  r.step_sizes = a;
  return r;
}

StochasticMetaDescent::Vector StochasticMetaDescent::StepSizesForDisplacement(
    const Vector& displacement, const Vector& gradient, double energy_scale) {
  if (!(std::isfinite(energy_scale) && energy_scale > 0)) {
    throw std::invalid_argument(
        "StochasticMetaDescent::StepSizesForDisplacement: energy_scale must be finite and > 0");
  }
  if (displacement.size() != gradient.size()) {
    throw std::invalid_argument("StochasticMetaDescent::StepSizesForDisplacement: displacement has size " +
                                std::to_string(displacement.size()) + ", gradient " +
                                std::to_string(gradient.size()));
  }
  if (!displacement.allFinite() || (displacement.array() < 0).any()) {
    throw std::invalid_argument(
        "StochasticMetaDescent::StepSizesForDisplacement: displacement must be finite and >= 0");
  }
  if (!gradient.allFinite()) {
    throw std::invalid_argument("StochasticMetaDescent::StepSizesForDisplacement: gradient is not finite");
  }
  const Vector squared = displacement.cwiseProduct(displacement);
  const double scaled_max =
      displacement.size() == 0 ? 0.0 : displacement.cwiseProduct(gradient).cwiseAbs().maxCoeff();
  return squared / std::max(energy_scale, scaled_max);
}

}  // namespace mvpose::adapt
