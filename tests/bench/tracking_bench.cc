// List Viterbi update per frame at the reference's size (tracking.md §3):
// ~1200 states per frame, K = 500, T = 50. Run single-threaded and pinned:
//   taskset -c 0 build/tests/bench/mvpose_bench_tracking
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "mvpose/tracking/list_viterbi.h"

namespace {

using mvpose::tracking::ListViterbi;
using mvpose::tracking::ListViterbiOptions;

// Transition tables shaped like the motion model's: most pairs far apart
// (low), a few near (high), so that the K best concentrate on a few lists.
std::vector<Eigen::MatrixXf> Tables(int n, int count, std::mt19937& rng) {
  std::normal_distribution<float> g(-60.f, 15.f);
  std::vector<Eigen::MatrixXf> out;
  for (int c = 0; c < count; ++c) {
    Eigen::MatrixXf m(n, n);
    for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = g(rng);
    out.push_back(m);
  }
  return out;
}

void BM_ListViterbiUpdate(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const int K = static_cast<int>(state.range(1));
  ListViterbiOptions o;
  o.k = K;
  o.window = 50;
  o.parallel = false;  // one core
  std::mt19937 rng(1);
  const auto tables = Tables(n, 4, rng);
  std::normal_distribution<double> e(-100, 10);
  std::vector<std::vector<double>> emissions(4, std::vector<double>(n));
  for (auto& v : emissions)
    for (double& x : v) x = e(rng);
  ListViterbi lv(o);
  lv.AddFrame(emissions[0], Eigen::MatrixXf());
  for (int f = 1; f < 60; ++f) lv.AddFrame(emissions[f % 4], tables[f % 4]);  // a full window
  int f = 0;
  for (auto _ : state) {
    lv.AddFrame(emissions[f % 4], tables[f % 4]);
    benchmark::DoNotOptimize(lv.CurrentState());
    ++f;
  }
  state.SetLabel("states " + std::to_string(n) + ", K " + std::to_string(K) + ", T 50");
}
BENCHMARK(BM_ListViterbiUpdate)->Args({1200, 500})->Args({400, 100})->Unit(benchmark::kMillisecond);

void BM_ListViterbiBest500(benchmark::State& state) {
  ListViterbiOptions o;
  o.k = 500;
  o.parallel = false;
  std::mt19937 rng(2);
  const auto tables = Tables(1200, 2, rng);
  std::vector<double> emission(1200, -100.0);
  ListViterbi lv(o);
  lv.AddFrame(emission, Eigen::MatrixXf());
  for (int f = 1; f < 60; ++f) lv.AddFrame(emission, tables[f % 2]);
  for (auto _ : state) benchmark::DoNotOptimize(lv.Best(500));
}
BENCHMARK(BM_ListViterbiBest500)->Unit(benchmark::kMillisecond);

}  // namespace
