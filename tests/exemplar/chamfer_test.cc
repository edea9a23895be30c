// Tests of the oriented chamfer distances (method/exemplar.md §4 (E2), (E3)).
#include "mvpose/exemplar/chamfer.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/exemplar/features.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

int CyclicBinDistance(int a, int b, int bins) {
  const int d = std::abs(a - b) % bins;
  return std::min(d, bins - d);
}

// Brute-force truncated distance from (x, y) to `points` whose bin is within
// `tol` of `bin` (bin < 0: any bin); points outside `roi` are not edges of
// the transform, and a query outside `roi` gives the truncation.
double BruteDt(const std::vector<EdgePoint>& points, const cv::Rect& roi, int x, int y, int bin,
               int bins, int tol, double trunc) {
  if (!roi.contains(cv::Point(x, y))) return trunc;
  double best = trunc;
  for (const EdgePoint& p : points) {
    if (!roi.contains(cv::Point(p.x, p.y))) continue;
    if (bin >= 0 && CyclicBinDistance(p.bin, bin, bins) > tol) continue;
    best = std::min(best, std::hypot(double(p.x - x), double(p.y - y)));
  }
  return best;
}

std::vector<EdgePoint> Shifted(const std::vector<EdgePoint>& pts, int dx, int dy) {
  std::vector<EdgePoint> out = pts;
  for (EdgePoint& p : out) {
    p.x = static_cast<std::int16_t>(p.x + dx);
    p.y = static_cast<std::int16_t>(p.y + dy);
  }
  return out;
}

void ExpectThrowsMentioning(const std::function<void()>& f, const std::string& word) {
  try {
    f();
    ADD_FAILURE() << "expected std::invalid_argument mentioning '" << word << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr(word));
  }
}

// Outline of the axis-aligned box [x0, x1] x [y0, y1] with 8-bin normals:
// vertical sides bin 0, horizontal sides bin 4.
std::vector<EdgePoint> BoxOutline(int x0, int y0, int x1, int y1) {
  std::vector<EdgePoint> pts;
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      const bool vertical = (x == x0 || x == x1), horizontal = (y == y0 || y == y1);
      if (!vertical && !horizontal) continue;
      EdgePoint p;
      p.x = static_cast<std::int16_t>(x);
      p.y = static_cast<std::int16_t>(y);
      p.bin = vertical ? 0 : 4;
      pts.push_back(p);
    }
  }
  return pts;
}

constexpr int kBins = 8;
constexpr float kTrunc = 30.f;

// n points uniformly in rect with uniform bins.
std::vector<EdgePoint> RandomPoints(int n, const cv::Rect& rect, std::mt19937* rng) {
  std::vector<EdgePoint> out;
  for (int i = 0; i < n; ++i) {
    out.push_back({static_cast<std::int16_t>(rect.x + static_cast<int>((*rng)() % rect.width)),
                   static_cast<std::int16_t>(rect.y + static_cast<int>((*rng)() % rect.height)),
                   static_cast<std::uint8_t>((*rng)() % kBins), 0});
  }
  return out;
}

TEST(ChamferUni, MeanOfStridedLookups) {
  std::mt19937 rng(testing::TestSeed());
  const cv::Rect roi(10, 20, 80, 60);
  const std::vector<EdgePoint> scene = RandomPoints(60, roi, &rng);
  const auto dt = OrientedDistanceTransform::Compute(EdgeMapFromPoints(scene, roi, kBins), 1, kTrunc);
  std::vector<EdgePoint> ex;
  for (int i = 0; i < 37; ++i) {
    ex.push_back({static_cast<std::int16_t>(static_cast<int>(rng() % 61) - 30),
                  static_cast<std::int16_t>(static_cast<int>(rng() % 61) - 30),
                  static_cast<std::uint8_t>(rng() % kBins), 0});
  }
  for (int stride : {1, 2, 3, 5, 40}) {
    for (const cv::Point loc : {cv::Point(50, 50), cv::Point(15, 25), cv::Point(200, 50)}) {
      double sum = 0;
      int n = 0;
      for (size_t i = 0; i < ex.size(); i += stride) {
        sum += BruteDt(scene, roi, loc.x + ex[i].x, loc.y + ex[i].y, ex[i].bin, kBins, 1, kTrunc);
        ++n;
      }
      EXPECT_NEAR(ChamferUni(ex, stride, loc.x, loc.y, dt), sum / n, 1e-4)
          << "stride " << stride << " loc " << loc;
    }
  }
  // Entirely outside the roi: every point contributes the truncation.
  EXPECT_FLOAT_EQ(ChamferUni(ex, 1, 1000, 1000, dt), kTrunc);
  // Empty: truncation.
  EXPECT_EQ(ChamferUni({}, 1, 0, 0, dt), kTrunc);
}

TEST(ChamferBi, ExemplarEqualToSceneAtItsLocationIsZero) {
  // Scene edges of a synthetic image (a rectangle and a disc).
  cv::Mat1b img(140, 180, static_cast<std::uint8_t>(40));
  cv::rectangle(img, cv::Point(30, 40), cv::Point(90, 110), cv::Scalar(190), cv::FILLED);
  cv::circle(img, cv::Point(130, 70), 25, cv::Scalar(220), cv::FILLED, cv::LINE_AA);
  const cv::Rect roi(20, 10, img.cols, img.rows);
  FeatureOptions options;
  const EdgeMap scene = ExtractEdges(img, cv::Mat(), roi, options);
  ASSERT_GT(scene.points.size(), 300u);
  const auto scene_dt =
      OrientedDistanceTransform::Compute(scene, options.orientation_tolerance_bins, options.dt_truncation);
  const int loc_x = 110, loc_y = 85;
  const std::vector<EdgePoint> ex = Shifted(scene.points, -loc_x, -loc_y);
  const auto ex_dt = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 10);
  const BiChamferScore s = ChamferBi(ex, ex_dt, loc_x, loc_y, scene, scene_dt);
  EXPECT_EQ(s.forward, 0.f);
  EXPECT_EQ(s.reverse, 0.f);
  EXPECT_EQ(s.total(), 0.f);
  EXPECT_EQ(s.reverse_points, static_cast<int>(scene.points.size()));
  EXPECT_EQ(ChamferUni(ex, 2, loc_x, loc_y, scene_dt), 0.f);
  // One pixel off: no longer perfect.
  EXPECT_GT(ChamferBi(ex, ex_dt, loc_x + 1, loc_y, scene, scene_dt).forward, 0.1f);
}

TEST(ChamferBi, ShiftAlongNormalGivesShift) {
  // A vertical line (normal along x, bin 0), exemplar at x = 0.
  std::vector<EdgePoint> ex;
  for (int y = -30; y <= 30; ++y) ex.push_back({0, static_cast<std::int16_t>(y), 0, 0});
  const auto ex_dt = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 10);
  EXPECT_EQ(ex_dt.roi(), cv::Rect(-10, -40, 21, 81));
  const cv::Rect roi(0, 0, 120, 100);
  const int loc_x = 50, loc_y = 50;
  for (int d : {1, 2, 3, 5, 8, 10, 12}) {
    const EdgeMap scene = EdgeMapFromPoints(Shifted(ex, loc_x + d, loc_y), roi, kBins);
    const auto scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
    const BiChamferScore s = ChamferBi(ex, ex_dt, loc_x, loc_y, scene, scene_dt);
    EXPECT_NEAR(s.forward, d, 1e-5) << d;
    if (d <= 10) {
      EXPECT_NEAR(s.reverse, d, 1e-5) << d;
      EXPECT_EQ(s.reverse_points, static_cast<int>(ex.size())) << d;
    } else {  // outside the 10 px crop: no reverse term
      EXPECT_EQ(s.reverse, 0.f);
      EXPECT_EQ(s.reverse_points, 0);
    }
    EXPECT_NEAR(ChamferUni(ex, 4, loc_x, loc_y, scene_dt), d, 1e-5) << d;
    // A wider crop (and an exemplar DT margin to match) takes the shifted line in.
    const auto ex_dt12 = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 12);
    const BiChamferScore wide = ChamferBi(ex, ex_dt12, loc_x, loc_y, scene, scene_dt, 12.f);
    EXPECT_EQ(wide.reverse_points, static_cast<int>(ex.size())) << d;
    EXPECT_NEAR(wide.reverse, d, 1e-5) << d;
  }
}

TEST(ChamferBi, OrientationMismatchIsNotAMatch) {
  std::vector<EdgePoint> ex;
  for (int y = -10; y <= 10; ++y) ex.push_back({0, static_cast<std::int16_t>(y), 0, 0});
  const cv::Rect roi(0, 0, 40, 40);
  std::vector<EdgePoint> scene_pts = Shifted(ex, 20, 20);
  for (EdgePoint& p : scene_pts) p.bin = 4;  // perpendicular orientation
  const EdgeMap scene = EdgeMapFromPoints(scene_pts, roi, kBins);
  for (int tol : {0, 1, 3}) {
    const auto scene_dt = OrientedDistanceTransform::Compute(scene, tol, kTrunc);
    EXPECT_EQ(ChamferUni(ex, 1, 20, 20, scene_dt), kTrunc) << tol;
  }
  // Tolerance 4 of 8 bins spans every bin.
  EXPECT_EQ(ChamferUni(ex, 1, 20, 20, OrientedDistanceTransform::Compute(scene, 4, kTrunc)), 0.f);
  // Bin 1 is a neighbour of bin 0: matched with tolerance 1, not with 0.
  for (EdgePoint& p : scene_pts) p.bin = 1;
  const EdgeMap scene1 = EdgeMapFromPoints(scene_pts, roi, kBins);
  EXPECT_EQ(ChamferUni(ex, 1, 20, 20, OrientedDistanceTransform::Compute(scene1, 1, kTrunc)), 0.f);
  EXPECT_EQ(ChamferUni(ex, 1, 20, 20, OrientedDistanceTransform::Compute(scene1, 0, kTrunc)), kTrunc);
}

TEST(ChamferBi, StrictSubsetHasPerfectUniButNotBi) {
  // Scene: a box outline; exemplar: its left side only (method/exemplar.md §4).
  const cv::Rect roi(0, 0, 100, 100);
  const std::vector<EdgePoint> box = BoxOutline(30, 20, 60, 70);
  const EdgeMap scene = EdgeMapFromPoints(box, roi, kBins);
  const auto scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
  const int loc_x = 30, loc_y = 45;
  std::vector<EdgePoint> ex;
  for (const EdgePoint& p : box) {
    if (p.x == 30) ex.push_back({0, static_cast<std::int16_t>(p.y - loc_y), p.bin, 0});
  }
  const auto ex_dt = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 10);
  const BiChamferScore s = ChamferBi(ex, ex_dt, loc_x, loc_y, scene, scene_dt);
  EXPECT_EQ(s.forward, 0.f);  // perfect d_uni
  EXPECT_GT(s.reverse, 1.f);  // d_bi is not perfect
  EXPECT_GT(s.total(), 1.f);
  // Crop: the left side itself and the first 10 px of the top and bottom sides.
  EXPECT_EQ(s.reverse_points, static_cast<int>(ex.size()) + 2 * 10);
  // Reverse term by brute force: the 20 horizontal-side points (bin 4) see no
  // exemplar point within one bin, so each contributes the truncation.
  const double expected = 20.0 * kTrunc / (ex.size() + 20);
  EXPECT_NEAR(s.reverse, expected, 1e-4);
  // Orientation-tolerant exemplar DT over all bins: the horizontal points at
  // distance 1..10 from the left side's end.
  const auto ex_dt_any = ExemplarDistanceTransform(ex, kBins, 4, kTrunc, 10);
  const BiChamferScore s_any = ChamferBi(ex, ex_dt_any, loc_x, loc_y, scene, scene_dt);
  EXPECT_NEAR(s_any.reverse, 2.0 * 55.0 / (ex.size() + 20), 1e-4);
}

TEST(ChamferBi, MatchesBruteForceOnRandomSets) {
  std::mt19937 rng(testing::TestSeed());
  const cv::Rect scene_roi(-5, 7, 90, 80);
  for (int trial = 0; trial < 40; ++trial) {
    const int tol = static_cast<int>(rng() % 3);
    const float crop = trial % 2 == 0 ? 10.f : 4.f;
    std::vector<EdgePoint> ex;
    const int n_ex = 1 + static_cast<int>(rng() % 50);
    for (int i = 0; i < n_ex; ++i) {
      ex.push_back({static_cast<std::int16_t>(static_cast<int>(rng() % 41) - 20),
                    static_cast<std::int16_t>(static_cast<int>(rng() % 51) - 25),
                    static_cast<std::uint8_t>(rng() % kBins), 0});
    }
    const cv::Point loc(scene_roi.x + static_cast<int>(rng() % scene_roi.width),
                        scene_roi.y + static_cast<int>(rng() % scene_roi.height));
    // Scene: some exemplar points, jittered, plus clutter.
    std::vector<EdgePoint> scene_pts;
    for (const EdgePoint& p : ex) {
      if (rng() % 3 == 0) continue;
      EdgePoint q = p;
      q.x = static_cast<std::int16_t>(loc.x + p.x + static_cast<int>(rng() % 5) - 2);
      q.y = static_cast<std::int16_t>(loc.y + p.y + static_cast<int>(rng() % 5) - 2);
      if (rng() % 4 == 0) q.bin = static_cast<std::uint8_t>((q.bin + 1) % kBins);
      if (scene_roi.contains(cv::Point(q.x, q.y))) scene_pts.push_back(q);
    }
    for (int i = 0; i < 80; ++i) {
      scene_pts.push_back({static_cast<std::int16_t>(scene_roi.x + rng() % scene_roi.width),
                           static_cast<std::int16_t>(scene_roi.y + rng() % scene_roi.height),
                           static_cast<std::uint8_t>(rng() % kBins), 0});
    }
    const EdgeMap scene = EdgeMapFromPoints(scene_pts, scene_roi, kBins);
    const auto scene_dt = OrientedDistanceTransform::Compute(scene, tol, kTrunc);
    const auto ex_dt = ExemplarDistanceTransform(ex, kBins, tol, kTrunc, 10);
    const BiChamferScore s = ChamferBi(ex, ex_dt, loc.x, loc.y, scene, scene_dt, crop);

    double forward = 0;
    for (const EdgePoint& p : ex) {
      forward += BruteDt(scene.points, scene_roi, loc.x + p.x, loc.y + p.y, p.bin, kBins, tol, kTrunc);
    }
    forward /= ex.size();
    double reverse = 0;
    int count = 0;
    const cv::Rect everywhere(-1000, -1000, 2000, 2000);
    for (const EdgePoint& q : scene.points) {
      const int x = q.x - loc.x, y = q.y - loc.y;
      if (BruteDt(ex, everywhere, x, y, -1, kBins, tol, kTrunc) > crop) continue;
      reverse += BruteDt(ex, everywhere, x, y, q.bin, kBins, tol, kTrunc);
      ++count;
    }
    if (count > 0) reverse /= count;
    EXPECT_NEAR(s.forward, forward, 1e-4) << trial;
    EXPECT_NEAR(s.reverse, reverse, 1e-4) << trial;
    EXPECT_EQ(s.reverse_points, count) << trial;
    // With the forward term given (as the lazy rankings do): bit-identical.
    const BiChamferScore given = ChamferBi(ChamferUni(ex, 1, loc.x, loc.y, scene_dt), ex_dt, loc.x, loc.y, scene, crop);
    EXPECT_EQ(given.total(), s.total()) << trial;
    EXPECT_EQ(given.reverse_points, s.reverse_points) << trial;
  }
}

TEST(ChamferBi, NoScenePointInCropGivesZeroReverse) {
  std::vector<EdgePoint> ex;
  for (int y = -5; y <= 5; ++y) ex.push_back({0, static_cast<std::int16_t>(y), 0, 0});
  const auto ex_dt = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 10);
  const EdgeMap scene = EdgeMapFromPoints({{90, 90, 0, 0}}, cv::Rect(0, 0, 100, 100), kBins);
  const auto scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
  const BiChamferScore s = ChamferBi(ex, ex_dt, 20, 20, scene, scene_dt);
  EXPECT_EQ(s.reverse, 0.f);
  EXPECT_EQ(s.reverse_points, 0);
  EXPECT_EQ(s.forward, kTrunc);
  // Empty scene, exemplar partly outside the scene roi.
  const EdgeMap empty = EdgeMapFromPoints({}, cv::Rect(0, 0, 100, 100), kBins);
  const BiChamferScore e = ChamferBi(ex, ex_dt, 0, 0,
                                     empty, OrientedDistanceTransform::Compute(empty, 1, kTrunc));
  EXPECT_EQ(e.forward, kTrunc);
  EXPECT_EQ(e.reverse_points, 0);
}

TEST(ChamferBetween, SymmetricZeroOnSelfAndSumOfUni) {
  std::mt19937 rng(testing::TestSeed());
  for (int trial = 0; trial < 10; ++trial) {
    std::vector<EdgePoint> a, b;
    for (int i = 0; i < 40; ++i) {
      a.push_back({static_cast<std::int16_t>(static_cast<int>(rng() % 41) - 20),
                   static_cast<std::int16_t>(static_cast<int>(rng() % 41) - 20),
                   static_cast<std::uint8_t>(rng() % kBins), 0});
      b.push_back({static_cast<std::int16_t>(static_cast<int>(rng() % 31) - 10),
                   static_cast<std::int16_t>(static_cast<int>(rng() % 41) - 25),
                   static_cast<std::uint8_t>(rng() % kBins), 0});
    }
    const auto dt_a = ExemplarDistanceTransform(a, kBins, 1, kTrunc, 10);
    const auto dt_b = ExemplarDistanceTransform(b, kBins, 1, kTrunc, 10);
    const float ab = ChamferBetween(a, dt_a, b, dt_b);
    EXPECT_EQ(ab, ChamferBetween(b, dt_b, a, dt_a));
    EXPECT_GT(ab, 0.f);
    EXPECT_FLOAT_EQ(ab, ChamferUni(a, 1, 0, 0, dt_b) + ChamferUni(b, 1, 0, 0, dt_a));
    EXPECT_EQ(ChamferBetween(a, dt_a, a, dt_a), 0.f);
    // Brute force of one direction (exemplar DTs cover every point of the other
    // set here, or give the truncation outside).
    double uni = 0;
    for (const EdgePoint& p : a) uni += BruteDt(b, dt_b.roi(), p.x, p.y, p.bin, kBins, 1, kTrunc);
    EXPECT_NEAR(ChamferUni(a, 1, 0, 0, dt_b), uni / a.size(), 1e-4);
  }
}

TEST(ExemplarDistanceTransform, RoiIsGrownBoundingBox) {
  const std::vector<EdgePoint> pts = {{-3, 4, 1, 0}, {5, -2, 2, 0}, {0, 0, 7, 0}};
  const auto dt = ExemplarDistanceTransform(pts, kBins, 0, kTrunc, 6);
  EXPECT_EQ(dt.roi(), cv::Rect(-9, -8, 9 + 6 + 5 + 1, 8 + 6 + 4 + 1));
  EXPECT_EQ(dt.At(5, -2, 2), 0.f);
  EXPECT_FLOAT_EQ(dt.At(5, 2, 2), 4.f);
  EXPECT_FLOAT_EQ(dt.At(5, -2, 1), 10.f);
  EXPECT_EQ(ExemplarDistanceTransform(pts, kBins, 0, kTrunc, 0).roi(), cv::Rect(-3, -2, 9, 7));
}

TEST(ChamferTable, EqualsChamferUniToTheBit) {
  std::mt19937 rng(testing::TestSeed());
  const cv::Rect roi(30, 40, 90, 70);
  const std::vector<EdgePoint> scene = RandomPoints(150, roi, &rng);
  const auto dt = OrientedDistanceTransform::Compute(EdgeMapFromPoints(scene, roi, kBins), 1, kTrunc);
  // Point sets of sizes around the unrolling widths, within [-35, 35] x [-45, 45].
  std::vector<std::vector<EdgePoint>> sets;
  for (int n : {0, 1, 7, 8, 15, 16, 17, 31, 32, 33, 64, 190}) {
    std::vector<EdgePoint> pts;
    for (int i = 0; i < n; ++i) {
      pts.push_back({static_cast<std::int16_t>(static_cast<int>(rng() % 71) - 35),
                     static_cast<std::int16_t>(static_cast<int>(rng() % 91) - 45),
                     static_cast<std::uint8_t>(rng() % kBins), 0});
    }
    sets.push_back(pts);
  }
  // Padded by the sets' bounds (every location in the roi takes the gather),
  // by too little (locations near the border fall back) and not at all.
  for (const cv::Rect bounds : {cv::Rect(-35, -45, 71, 91), cv::Rect(-10, -10, 21, 21), cv::Rect()}) {
    ChamferTable table(dt, bounds);
    std::vector<std::pair<std::uint32_t, int>> ids;  // set index -> (sets index, stride)
    for (std::size_t i = 0; i < sets.size(); ++i) {
      for (int stride : {1, 2, 3}) {
        EXPECT_EQ(table.Add(sets[i], stride), ids.size());
        ids.push_back({static_cast<std::uint32_t>(i), stride});
      }
    }
    ASSERT_EQ(table.size(), ids.size());
    EXPECT_GT(table.bytes(), 0u);
    for (int y = roi.y - 50; y < roi.br().y + 50; y += 7) {
      for (int x = roi.x - 40; x < roi.br().x + 40; x += 5) {
        for (std::uint32_t id = 0; id < ids.size(); ++id) {
          const auto& [i, stride] = ids[id];
          ASSERT_EQ(table.Uni(id, x, y), ChamferUni(sets[i], stride, x, y, dt))
              << "bounds " << bounds << " set size " << sets[i].size() << " stride " << stride << " at " << x << ","
              << y;
        }
      }
    }
  }
}

TEST(ChamferBi, EveryReverseKernelEqualsTheDirectReverseTermToTheBit) {
  std::mt19937 rng(testing::TestSeed());
  const cv::Rect roi(20, 30, 120, 150);
  const std::vector<EdgePoint> scene_pts = RandomPoints(500, roi, &rng);
  const EdgeMap scene = EdgeMapFromPoints(scene_pts, roi, kBins);
  const auto scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
  int with_reverse = 0, ties = 0;
  for (int trial = 0; trial < 30; ++trial) {
    std::vector<EdgePoint> ex;
    for (int i = 0; i < 40 + trial * 7; ++i) {
      ex.push_back({static_cast<std::int16_t>(static_cast<int>(rng() % 61) - 30),
                    static_cast<std::int16_t>(static_cast<int>(rng() % 91) - 45),
                    static_cast<std::uint8_t>(rng() % kBins), 0});
    }
    const auto ex_dt = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 10);
    for (int k = 0; k < 20; ++k) {
      const int x = roi.x - 30 + static_cast<int>(rng() % (roi.width + 60));
      const int y = roi.y - 40 + static_cast<int>(rng() % (roi.height + 80));
      // Crops at distances that occur (5 = |(3, 4)|): points exactly at the crop are in.
      const float crop = k % 2 ? 5.f : 10.f;
      for (const EdgePoint& q : scene.points) ties += ex_dt.AtAny(q.x - x, q.y - y) == crop;
      // The reference: the reverse term from the exemplar's points directly.
      const BiChamferScore direct = ChamferBiDirect(ex, x, y, scene, scene_dt, 1, kTrunc, 10, crop);
      with_reverse += direct.reverse_points > 0;
      for (GatherKernel kernel : {GatherKernel::kScalar, GatherKernel::kAvx512}) {
        if (!GatherKernelAvailable(kernel)) continue;
        const BiChamferScore got = ChamferBi(1.f, ex_dt, x, y, scene, crop, kernel);
        ASSERT_EQ(got.reverse, direct.reverse)
            << GatherKernelName(kernel) << " trial " << trial << " at " << x << "," << y;
        ASSERT_EQ(got.reverse_points, direct.reverse_points)
            << GatherKernelName(kernel) << " trial " << trial << " at " << x << "," << y;
      }
    }
  }
  EXPECT_GT(with_reverse, 300);
  EXPECT_GT(ties, 20) << "scene points exactly at the crop";
  EXPECT_TRUE(GatherKernelAvailable(BestGatherKernel()));
}

TEST(ChamferBiDirect, EqualsChamferBiWithTheExemplarsDtToTheBit) {
  std::mt19937 rng(testing::TestSeed());
  const cv::Rect roi(20, 30, 120, 150);
  const std::vector<EdgePoint> scene_pts = RandomPoints(400, roi, &rng);
  const EdgeMap scene = EdgeMapFromPoints(scene_pts, roi, kBins);
  const auto scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
  int compared = 0, with_reverse = 0;
  for (int trial = 0; trial < 40; ++trial) {
    // An outline-like set: a noisy closed curve, some bins missing.
    std::vector<EdgePoint> ex;
    const int n = 20 + static_cast<int>(rng() % 200);
    const double a = 15 + rng() % 30, b = 30 + rng() % 50;
    const int bins_used = 1 + static_cast<int>(rng() % kBins);
    for (int i = 0; i < n; ++i) {
      const double t = 2 * M_PI * i / n;
      ex.push_back({static_cast<std::int16_t>(std::lround(a * std::cos(t)) + static_cast<int>(rng() % 3) - 1),
                    static_cast<std::int16_t>(std::lround(b * std::sin(t)) + static_cast<int>(rng() % 3) - 1),
                    static_cast<std::uint8_t>(rng() % bins_used), 0});
    }
    const int tol = static_cast<int>(trial % 3);
    const int margin = 8 + static_cast<int>(rng() % 8);
    const float trunc = trial % 2 ? kTrunc : 17.5f;
    const float crop = trial % 4 == 0 ? 4.f : 10.f;
    const auto ex_dt = ExemplarDistanceTransform(ex, kBins, tol, trunc, margin);
    for (int k = 0; k < 6; ++k) {
      const int x = roi.x - 20 + static_cast<int>(rng() % (roi.width + 40));
      const int y = roi.y - 20 + static_cast<int>(rng() % (roi.height + 40));
      const BiChamferScore want = ChamferBi(ex, ex_dt, x, y, scene, scene_dt, crop);
      const BiChamferScore got = ChamferBiDirect(ex, x, y, scene, scene_dt, tol, trunc, margin, crop);
      ASSERT_EQ(got.forward, want.forward) << "trial " << trial << " at " << x << "," << y;
      ASSERT_EQ(got.reverse, want.reverse) << "trial " << trial << " at " << x << "," << y;
      ASSERT_EQ(got.reverse_points, want.reverse_points) << "trial " << trial << " at " << x << "," << y;
      ++compared;
      with_reverse += want.reverse_points > 0;
    }
  }
  EXPECT_GT(with_reverse, compared / 2) << "most placements should have scene points in the crop";
}

TEST(ChamferTable, BadInputThrows) {
  const OrientedDistanceTransform empty;
  ExpectThrowsMentioning([&] { ChamferTable t(empty); }, "dt");
  const auto dt = OrientedDistanceTransform::Compute(EdgeMapFromPoints({{5, 5, 0, 0}}, cv::Rect(0, 0, 20, 20), kBins),
                                                     1, kTrunc);
  ChamferTable table(dt, cv::Rect(-5, -5, 11, 11));
  const std::vector<EdgePoint> pts = {{0, 0, 0, 0}};
  ExpectThrowsMentioning([&] { table.Add(pts, 0); }, "stride");
  const std::vector<EdgePoint> bad_bin = {{0, 0, 8, 0}};
  ExpectThrowsMentioning([&] { table.Add(bad_bin, 1); }, "bin");
  EXPECT_EQ(table.size(), 0u);
  ExpectThrowsMentioning([&] { ChamferTable t(dt, cv::Rect(-30000, -30000, 60001, 60001)); }, "2^31");
}

TEST(Chamfer, BadInputThrows) {
  const std::vector<EdgePoint> ex = {{0, 0, 0, 0}, {1, 0, 3, 0}};
  const auto ex_dt = ExemplarDistanceTransform(ex, kBins, 1, kTrunc, 10);
  const EdgeMap scene = EdgeMapFromPoints({{5, 5, 0, 0}}, cv::Rect(0, 0, 20, 20), kBins);
  const auto scene_dt = OrientedDistanceTransform::Compute(scene, 1, kTrunc);
  const OrientedDistanceTransform empty;
  const std::vector<EdgePoint> origin = {{0, 0, 0, 0}};

  ExpectThrowsMentioning([&] { ChamferUni(ex, 0, 0, 0, scene_dt); }, "stride");
  ExpectThrowsMentioning([&] { ChamferUni(ex, 1, 0, 0, empty); }, "dt");
  const std::vector<EdgePoint> bad_bin = {{0, 0, 8, 0}};
  ExpectThrowsMentioning([&] { ChamferUni(bad_bin, 1, 0, 0, scene_dt); }, "bin");

  ExpectThrowsMentioning([&] { ExemplarDistanceTransform({}, kBins, 1, kTrunc, 10); }, "points");
  ExpectThrowsMentioning([&] { ExemplarDistanceTransform(ex, kBins, 1, kTrunc, -1); }, "margin");
  ExpectThrowsMentioning([&] { ExemplarDistanceTransform(ex, kBins, -1, kTrunc, 1); },
                         "orientation_tolerance_bins");
  ExpectThrowsMentioning([&] { ExemplarDistanceTransform(bad_bin, kBins, 1, kTrunc, 1); }, "bin");

  ExpectThrowsMentioning([&] { ChamferBi(ex, empty, 0, 0, scene, scene_dt); }, "exemplar_dt");
  ExpectThrowsMentioning([&] { ChamferBi(ex, ex_dt, 0, 0, scene, empty); }, "scene_dt");
  const auto ex_dt4 = ExemplarDistanceTransform(origin, 4, 1, kTrunc, 10);
  ExpectThrowsMentioning([&] { ChamferBi(ex, ex_dt4, 0, 0, scene, scene_dt); }, "bins");
  ExpectThrowsMentioning([&] { ChamferBi(ex, ex_dt, 0, 0, scene, scene_dt, -1.f); }, "crop_px");
  ExpectThrowsMentioning([&] { ChamferBi(ex, ex_dt, 0, 0, scene, scene_dt, kTrunc); }, "crop_px");
  EdgeMap broken = scene;
  broken.row_begin.pop_back();
  ExpectThrowsMentioning([&] { ChamferBi(ex, ex_dt, 0, 0, broken, scene_dt); }, "row_begin");
  EdgeMap bad_scene = scene;
  bad_scene.points[0].bin = 9;
  ExpectThrowsMentioning([&] { ChamferBi(ex, ex_dt, 5, 5, bad_scene, scene_dt); }, "bin");

  ExpectThrowsMentioning([&] { ChamferBiDirect({}, 0, 0, scene, scene_dt, 1, kTrunc, 10); }, "empty");
  ExpectThrowsMentioning([&] { ChamferBiDirect(ex, 0, 0, scene, scene_dt, 1, kTrunc, -1); }, "margin");
  ExpectThrowsMentioning([&] { ChamferBiDirect(ex, 0, 0, scene, scene_dt, -1, kTrunc, 10); }, "tolerance");
  ExpectThrowsMentioning([&] { ChamferBiDirect(ex, 0, 0, scene, scene_dt, 1, kTrunc, 10, kTrunc); }, "crop_px");
  ExpectThrowsMentioning([&] { ChamferBiDirect(bad_bin, 0, 0, scene, scene_dt, 1, kTrunc, 10); }, "bin");
  ExpectThrowsMentioning([&] { ChamferBiDirect(ex, 0, 0, broken, scene_dt, 1, kTrunc, 10); }, "row_begin");
  // A row index that runs backwards inside the box (both ends still right).
  EdgeMap backwards = EdgeMapFromPoints({{5, 5, 0, 0}, {6, 6, 0, 0}, {7, 7, 0, 0}}, cv::Rect(0, 0, 20, 20), kBins);
  backwards.row_begin[6] = 3;
  backwards.row_begin[7] = 1;
  for (GatherKernel k : {GatherKernel::kScalar, GatherKernel::kAvx512}) {
    if (!GatherKernelAvailable(k)) continue;
    ExpectThrowsMentioning([&] { ChamferBi(0.f, ex_dt, 5, 5, backwards, 5.f, k); }, "monotonic");
  }
  ExpectThrowsMentioning([&] { ChamferBiDirect(ex, 5, 5, backwards, scene_dt, 1, kTrunc, 10); }, "monotonic");

  const auto dt4 = ExemplarDistanceTransform(origin, 4, 1, kTrunc, 10);
  ExpectThrowsMentioning([&] { ChamferBetween(ex, ex_dt, ex, dt4); }, "bins");
  ExpectThrowsMentioning([&] { ChamferBetween(ex, ex_dt, ex, empty); }, "dt_b");
}

}  // namespace
}  // namespace mvpose::exemplar
