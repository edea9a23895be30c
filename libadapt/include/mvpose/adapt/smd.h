// Stochastic first-order descent with per-parameter adaptive step sizes
// (method/adapt.md B5, (S11)-(S12); Bray et al. 2007, after Schraudolph's
// stochastic meta-descent with the Hessian-vector product H v replaced by v):
//   q_{i+1} = q_i - a_i (x) g_i
//   a_i     = a_{i-1} (x) exp(mu_g g_i (x) v_i)          (i >= 1)
//   v_{i+1} = lambda_g v_i + a_i (x) (g_i - lambda_g v_i),  v_0 = 0
// ((x): element-wise product). v is an exponential average of the recent
// steps, so a step size grows while successive gradients of a parameter
// agree in sign and shrinks when they oscillate. The gradient may be
// stochastic (e.g. evaluated on a random subset of the data).
#pragma once

#include <functional>
#include <string>

#include <Eigen/Core>

namespace mvpose::adapt {

struct SmdOptions {
  double mu_g = 0.05;     // meta step size (per unit of the objective)
  double lambda_g = 0.6;  // decay of the step average v
  int max_iterations = 80;
  // Stop when ||g|| (Euclidean, in the units of the callback) drops below
  // this. The method does not give a value (method/adapt.md E.10).
  double gradient_tolerance = 1e-6;
  // |mu_g g_k v_k| is clamped to this per iteration, so that a step size
  // changes by at most a factor exp(+-max_log_step_change) (method/adapt.md
  // E.10 asks for a clamp; the value is ours: at most doubling or halving).
  double max_log_step_change = 0.6931471805599453;

  bool IsValid(std::string* why = nullptr) const;
};

class StochasticMetaDescent {
 public:
  using Vector = Eigen::VectorXd;
  // Returns the objective at x and writes its (possibly stochastic) gradient
  // to *gradient (resized by the callee or already of x's size).
  using GradientFunction = std::function<double(const Vector& x, Vector* gradient)>;
  // Called after every update with the iteration count so far and the new
  // parameters, which it may modify (e.g. to wrap angles). Returning false
  // stops the descent.
  using IterationCallback = std::function<bool(int iteration, Vector* x)>;

  struct Result {
    Vector x;                     // the last iterate
    int iterations = 0;           // updates performed
    int evaluations = 0;          // gradient evaluations
    double last_value = 0;        // objective returned by the last evaluation
    double last_gradient_norm = 0;
    bool converged = false;       // stopped by gradient_tolerance
    Vector step_sizes;            // a at the end
  };

  // Throws std::invalid_argument for invalid options.
  explicit StochasticMetaDescent(const SmdOptions& options = {});

  const SmdOptions& options() const { return options_; }

  // Minimises from x0 with initial step sizes a_0 (>= 0 each, in units of
  // parameter^2 per objective unit; a step size of 0 holds that parameter
  // fixed, since the update is multiplicative). Throws std::invalid_argument
  // if sizes differ or a_0 has a negative or non-finite entry, and
  // std::runtime_error if the callback returns a non-finite gradient.
  Result Minimize(const GradientFunction& f, const Vector& x0, const Vector& initial_step_sizes,
                  const IterationCallback& callback = nullptr) const;

  // Initial step sizes from "typical step" sizes in parameter units (e.g.
  // 1 cm, 2 degrees), independent of how the parameters are scaled:
  //   a_0[k] = displacement[k]^2 / max(energy_scale, max_j |displacement[j] g_0[j]|).
  // The first step -a_0 (x) g_0 then moves parameter k by at most
  // displacement[k], and the most affected one by exactly that much when
  // the predicted change of the objective for a typical step exceeds
  // energy_scale; near a minimum (small g_0) the steps stay small instead of
  // growing without bound. A zero displacement holds a parameter fixed.
  // Throws std::invalid_argument for mismatched sizes, a negative or
  // non-finite entry or a non-positive energy_scale.
  static Vector StepSizesForDisplacement(const Vector& displacement, const Vector& gradient,
                                         double energy_scale);

 private:
  SmdOptions options_;
};

}  // namespace mvpose::adapt
