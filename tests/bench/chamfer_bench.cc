// d_uni (E2) and the reverse term of d_bi (E3) at the sizes of the default
// tree's matching: a scene DT of a 640 x 480 view's person region (about
// 200 x 300 px, 8 orientation bins), leaf exemplars of 190 points, scene
// edges of about 400 points. ChamferUni against ChamferTable; ChamferBi's
// reverse term with each kernel the CPU has. Run pinned:
//   taskset -c 0 build/tests/bench/mvpose_bench_chamfer
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/features.h"

namespace {

using namespace mvpose::exemplar;

constexpr int kBins = 8;
constexpr float kTrunc = 30.f;

std::vector<EdgePoint> RandomPoints(int n, const cv::Rect& r, std::mt19937& rng) {
  std::vector<EdgePoint> out;
  for (int i = 0; i < n; ++i) {
    out.push_back({static_cast<std::int16_t>(r.x + static_cast<int>(rng() % r.width)),
                   static_cast<std::int16_t>(r.y + static_cast<int>(rng() % r.height)),
                   static_cast<std::uint8_t>(rng() % kBins), 0});
  }
  return out;
}

struct Fixture {
  cv::Rect roi{100, 80, 200, 300};
  EdgeMap scene;
  OrientedDistanceTransform scene_dt;
  std::vector<std::vector<EdgePoint>> exemplars;  // 64 leaves, exemplar coordinates
  std::vector<cv::Point> locations;               // inside the roi
  Fixture() {
    std::mt19937 rng(7);
    scene = EdgeMapFromPoints(RandomPoints(400, roi, rng), roi, kBins);
    scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
    for (int e = 0; e < 64; ++e) exemplars.push_back(RandomPoints(190, cv::Rect(-35, -90, 71, 181), rng));
    for (int k = 0; k < 256; ++k)
      locations.emplace_back(roi.x + static_cast<int>(rng() % roi.width), roi.y + static_cast<int>(rng() % roi.height));
  }
};

const Fixture& F() {
  static const Fixture f;
  return f;
}

void BM_ChamferUni(benchmark::State& state) {
  const Fixture& f = F();
  std::size_t k = 0;
  for (auto _ : state) {
    const cv::Point& p = f.locations[k % f.locations.size()];
    benchmark::DoNotOptimize(ChamferUni(f.exemplars[k % f.exemplars.size()], 1, p.x, p.y, f.scene_dt));
    ++k;
  }
  state.SetLabel("190 points, bounds-checked look-ups");
}
BENCHMARK(BM_ChamferUni);

void BM_ChamferTableUni(benchmark::State& state) {
  const Fixture& f = F();
  cv::Rect bounds;
  for (const auto& e : f.exemplars) bounds |= PointBounds(e);
  ChamferTable table(f.scene_dt, bounds);
  for (const auto& e : f.exemplars) table.Add(e, 1);
  std::size_t k = 0;
  for (auto _ : state) {
    const cv::Point& p = f.locations[k % f.locations.size()];
    benchmark::DoNotOptimize(table.Uni(static_cast<std::uint32_t>(k % f.exemplars.size()), p.x, p.y));
    ++k;
  }
  state.SetLabel("190 points, precomputed offsets");
}
BENCHMARK(BM_ChamferTableUni);

void BM_ChamferBiReverse(benchmark::State& state) {
  const auto kernel = static_cast<GatherKernel>(state.range(0));
  if (!GatherKernelAvailable(kernel)) {
    state.SkipWithError("this CPU lacks the kernel");
    return;
  }
  const Fixture& f = F();
  std::vector<OrientedDistanceTransform> dts;
  for (const auto& e : f.exemplars) dts.push_back(ExemplarDistanceTransform(e, kBins, 1, kTrunc, 10));
  std::size_t k = 0;
  for (auto _ : state) {
    const cv::Point& p = f.locations[k % f.locations.size()];
    benchmark::DoNotOptimize(ChamferBi(0.f, dts[k % dts.size()], p.x, p.y, f.scene, 10.f, kernel));
    ++k;
  }
  state.SetLabel(std::string("400 scene points, reverse term only, ") + GatherKernelName(kernel));
}
BENCHMARK(BM_ChamferBiReverse)->Arg(static_cast<int>(GatherKernel::kScalar))->Arg(static_cast<int>(GatherKernel::kAvx512));

}  // namespace
