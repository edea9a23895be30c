// Small helpers the experiments (experiment.cc, adaptation_experiment.cc)
// share for their progress lines and Markdown tables.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>

#include "mvpose/evaluation.h"

namespace mvpose::experiment_text {

inline double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// x with `digits` decimals; "n/a" when not finite.
inline std::string Fixed(double x, int digits = 1) {
  if (!std::isfinite(x)) return "n/a";
  char b[64];
  std::snprintf(b, sizeof(b), "%.*f", digits, x);
  return b;
}

// "mean (std), turned T %, matched/total" of one evaluation.
inline std::string Cell(const EvaluationResult& e) {
  return Fixed(e.mean_cm) + " (" + Fixed(e.std_cm) + "), turned " + Fixed(100 * e.turned_fraction, 0) + " %, " +
         std::to_string(e.matched) + "/" + std::to_string(e.matched + e.missing);
}

// "mean (std), turned T %, N matched" of pooled evaluations.
inline std::string Cell(const PooledEvaluation& p) {
  return Fixed(p.mean_cm) + " (" + Fixed(p.std_cm) + "), turned " + Fixed(100 * p.turned_fraction, 0) + " %, " +
         std::to_string(p.count) + " matched";
}

}  // namespace mvpose::experiment_text
