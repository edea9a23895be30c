#include "mvpose/adapt/smd.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "test_utils.h"

namespace mvpose::adapt {
namespace {

using Vector = Eigen::VectorXd;

// E = 1/2 sum_k h_k (x_k - c_k)^2, an anisotropic bowl.
struct Bowl {
  Vector h, c;
  double operator()(const Vector& x, Vector* g) const {
    const Vector d = x - c;
    *g = h.cwiseProduct(d);
    return 0.5 * d.dot(h.cwiseProduct(d));
  }
};

TEST(StochasticMetaDescent, FollowsTheUpdateRule) {
  // Three iterations by hand from (S11)-(S12) on a 2-D bowl.
  Bowl bowl{Vector(2), Vector(2)};
  bowl.h << 2.0, 0.5;
  bowl.c << 1.0, -2.0;
  SmdOptions o;
  o.max_iterations = 3;
  o.max_log_step_change = 100;  // no clamping here
  const Vector x0 = Vector::Zero(2);
  Vector a(2);
  a << 0.1, 0.3;
  const auto r = StochasticMetaDescent(o).Minimize(bowl, x0, a);

  Vector x = x0, v = Vector::Zero(2), g(2);
  for (int i = 0; i < 3; ++i) {
    bowl(x, &g);
    if (i > 0) {
      for (int k = 0; k < 2; ++k) a[k] = a[k] * std::exp(0.05 * g[k] * v[k]);
    }
    x = x - a.cwiseProduct(g);
    for (int k = 0; k < 2; ++k) v[k] = 0.6 * v[k] + a[k] * (g[k] - 0.6 * v[k]);
  }
  EXPECT_EQ(r.iterations, 3);
  EXPECT_EQ(r.evaluations, 3);
  EXPECT_THAT(r.x, testing::EigenNear(x, 1e-14));
  EXPECT_THAT(r.step_sizes, testing::EigenNear(a, 1e-14));
}

TEST(StochasticMetaDescent, StepSizeGrowsWhileGradientsAgreeAndShrinksWhenTheyOscillate) {
  // Parameter 0 takes tiny steps on a gentle slope (gradients agree);
  // parameter 1 overshoots (a h > 2 oscillates).
  Bowl bowl{Vector(2), Vector(2)};
  bowl.h << 1.0, 10.0;
  bowl.c << 5.0, 1.0;
  SmdOptions o;
  o.max_iterations = 10;
  Vector a0(2);
  a0 << 0.01, 0.25;
  const auto r = StochasticMetaDescent(o).Minimize(bowl, Vector::Zero(2), a0);
  EXPECT_GT(r.step_sizes[0], a0[0]);
  EXPECT_LT(r.step_sizes[1], a0[1]);
}

TEST(StochasticMetaDescent, ConvergesOnABowlAndStopsAtTheGradientTolerance) {
  Bowl bowl{Vector(4), Vector(4)};
  bowl.h << 1.0, 3.0, 0.2, 8.0;
  bowl.c << 0.3, -1.0, 2.0, 0.5;
  SmdOptions o;
  o.max_iterations = 2000;
  o.gradient_tolerance = 1e-8;
  const Vector a0 = Vector::Constant(4, 0.05);
  const auto r = StochasticMetaDescent(o).Minimize(bowl, Vector::Zero(4), a0);
  EXPECT_TRUE(r.converged);
  EXPECT_LT(r.iterations, o.max_iterations);
  EXPECT_LT(r.last_gradient_norm, 1e-8);
  // |x - c| <= |g| / min(h) = 1e-8 / 0.2.
  EXPECT_THAT(r.x, testing::EigenNear(bowl.c, 5e-8));
}

TEST(StochasticMetaDescent, StopsAtMaxIterationsAndHoldsZeroStepParametersFixed) {
  Bowl bowl{Vector(3), Vector(3)};
  bowl.h << 1.0, 1.0, 1.0;
  bowl.c << 1.0, 1.0, 1.0;
  SmdOptions o;
  o.max_iterations = 80;
  Vector a0(3);
  a0 << 0.1, 0.0, 0.1;
  Vector x0(3);
  x0 << 0.0, -0.7, 0.0;
  const auto r = StochasticMetaDescent(o).Minimize(bowl, x0, a0);
  EXPECT_EQ(r.iterations, 80);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.x[1], -0.7);
  EXPECT_EQ(r.step_sizes[1], 0.0);
  EXPECT_NEAR(r.x[0], 1.0, 1e-3);
}

TEST(StochasticMetaDescent, NoisyGradientsStillReachTheMinimum) {
  // Gradient noise of std 0.3 on a unit bowl: the average of the last
  // iterates lands near the centre.
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> noise(0.0, 0.3);
  Vector c(3);
  c << 2.0, -1.0, 0.5;
  auto f = [&](const Vector& x, Vector* g) {
    *g = x - c;
    for (int k = 0; k < 3; ++k) (*g)[k] += noise(rng);
    return 0.5 * (x - c).squaredNorm();
  };
  SmdOptions o;
  o.max_iterations = 200;
  Vector mean = Vector::Zero(3);
  int count = 0;
  auto cb = [&](int it, Vector* x) {
    if (it > 100) {
      mean += *x;
      ++count;
    }
    return true;
  };
  const auto r = StochasticMetaDescent(o).Minimize(f, Vector::Zero(3), Vector::Constant(3, 0.1), cb);
  mean /= count;
  EXPECT_EQ(r.iterations, 200);
  // Start at distance |c| = 2.3; the mean of 100 iterates is within 0.15.
  EXPECT_LT((mean - c).norm(), 0.15);
}

TEST(StochasticMetaDescent, CallbackCanModifyAndStop) {
  Bowl bowl{Vector::Ones(1), Vector::Constant(1, 10.0)};
  int calls = 0;
  auto cb = [&](int it, Vector* x) {
    ++calls;
    (*x)[0] = std::min((*x)[0], 0.5);  // a projection
    return it < 5;
  };
  const auto r = StochasticMetaDescent().Minimize(bowl, Vector::Zero(1), Vector::Constant(1, 1.0), cb);
  EXPECT_EQ(calls, 5);
  EXPECT_EQ(r.iterations, 5);
  EXPECT_EQ(r.x[0], 0.5);
}

TEST(StochasticMetaDescent, StepSizesForDisplacementGiveTheRequestedFirstStep) {
  Vector d(3), g(3);
  d << 0.01, 0.035, 0.0;
  g << 250.0, -4.0, 9.0;
  const Vector a = StochasticMetaDescent::StepSizesForDisplacement(d, g, 1.0);
  const Vector step = a.cwiseProduct(g);
  // Scaled gradients |d g| = 2.5, 0.14, 0: parameter 0 moves by exactly d_0.
  EXPECT_NEAR(std::abs(step[0]), d[0], 1e-15);
  EXPECT_LE(std::abs(step[1]), d[1]);
  EXPECT_NEAR(std::abs(step[1]), d[1] * 0.14 / 2.5, 1e-15);
  EXPECT_EQ(a[2], 0.0);
  // Below the energy scale (2.5 < 4) the steps shrink with the gradient.
  const Vector small = StochasticMetaDescent::StepSizesForDisplacement(d, g, 4.0);
  EXPECT_NEAR(std::abs(small[0] * g[0]), d[0] * 2.5 / 4.0, 1e-15);
  // A zero gradient gives d^2 / energy_scale.
  EXPECT_THAT(StochasticMetaDescent::StepSizesForDisplacement(d, Vector::Zero(3), 2.0),
              testing::EigenNear(Vector(d.cwiseProduct(d) / 2.0), 1e-18));
}

TEST(StochasticMetaDescent, BadInputThrows) {
  SmdOptions o;
  o.lambda_g = 1.5;
  EXPECT_THROW(StochasticMetaDescent{o}, std::invalid_argument);
  Bowl bowl{Vector::Ones(2), Vector::Zero(2)};
  const StochasticMetaDescent smd;
  EXPECT_THROW(smd.Minimize(bowl, Vector::Zero(2), Vector::Ones(3)), std::invalid_argument);
  EXPECT_THROW(smd.Minimize(bowl, Vector::Zero(2), Vector::Constant(2, -1.0)), std::invalid_argument);
  auto nan_grad = [](const Vector& x, Vector* g) {
    *g = Vector::Constant(x.size(), std::nan(""));
    return 0.0;
  };
  EXPECT_THROW(smd.Minimize(nan_grad, Vector::Zero(2), Vector::Ones(2)), std::runtime_error);
  EXPECT_THROW(StochasticMetaDescent::StepSizesForDisplacement(Vector::Ones(2), Vector::Ones(3), 1.0),
               std::invalid_argument);
  EXPECT_THROW(StochasticMetaDescent::StepSizesForDisplacement(Vector::Ones(2), Vector::Ones(2), 0.0),
               std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::adapt
