// Tests of oriented edge extraction and the multi-feature distance transform
// (method/exemplar.md §4 (E1), method/mvpose.md §1 items 7-8).
#include "mvpose/exemplar/features.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

constexpr double kPi = std::numbers::pi;

int CyclicBinDistance(int a, int b, int bins) {
  const int d = std::abs(a - b) % bins;
  return std::min(d, bins - d);
}

// Brute-force (E1): distance from pixel (x, y) to the nearest point whose bin
// is within `tol` of `bin` (bin < 0: any bin), clamped to `trunc`.
float BruteForceDt(const std::vector<EdgePoint>& points, int x, int y, int bin, int bins, int tol,
                   float trunc) {
  double best = std::numeric_limits<double>::infinity();
  for (const EdgePoint& p : points) {
    if (bin >= 0 && CyclicBinDistance(p.bin, bin, bins) > tol) continue;
    best = std::min(best, std::hypot(double(p.x - x), double(p.y - y)));
  }
  return static_cast<float>(std::min(best, double(trunc)));
}

void ExpectThrowsMentioning(const std::function<void()>& f, const std::string& word) {
  try {
    f();
    ADD_FAILURE() << "expected std::invalid_argument mentioning '" << word << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr(word));
  }
}

// Checks the structural invariants of an EdgeMap.
void ExpectConsistent(const EdgeMap& map) {
  ASSERT_EQ(map.bins.size(), map.roi.size());
  ASSERT_EQ(map.row_begin.size(), static_cast<size_t>(map.roi.height) + 1);
  EXPECT_EQ(map.row_begin.front(), 0);
  EXPECT_EQ(map.row_begin.back(), static_cast<int>(map.points.size()));
  for (int r = 0; r < map.roi.height; ++r) {
    ASSERT_LE(map.row_begin[r], map.row_begin[r + 1]);
    for (int i = map.row_begin[r]; i < map.row_begin[r + 1]; ++i) {
      const EdgePoint& p = map.points[i];
      EXPECT_EQ(p.y, map.roi.y + r);
      if (i > map.row_begin[r]) {
        EXPECT_LT(map.points[i - 1].x, p.x);
      }
      EXPECT_EQ(map.bins(p.y - map.roi.y, p.x - map.roi.x), p.bin);
      EXPECT_LT(p.bin, map.orientation_bins);
    }
  }
  EXPECT_EQ(static_cast<size_t>(cv::countNonZero(map.bins != kNoEdge)), map.points.size());
}

// ---------------------------------------------------------------- OrientationBin

TEST(OrientationBin, SpecialAngles) {
  EXPECT_EQ(OrientationBin(0.0, 8), 0);
  EXPECT_EQ(OrientationBin(kPi, 8), 0);
  EXPECT_EQ(OrientationBin(-kPi, 8), 0);
  EXPECT_EQ(OrientationBin(2 * kPi, 8), 0);
  EXPECT_EQ(OrientationBin(kPi / 2, 8), 4);
  EXPECT_EQ(OrientationBin(-kPi / 2, 8), 4);
  EXPECT_EQ(OrientationBin(-1e-6, 8), 7);
  EXPECT_EQ(OrientationBin(-1e-20, 8), 7);  // pi - 1e-20 rounds to pi
  EXPECT_EQ(OrientationBin(-0.0, 8), 0);
  EXPECT_EQ(OrientationBin(kPi - 1e-9, 8), 7);
  EXPECT_EQ(OrientationBin(1e-9, 8), 0);
  EXPECT_EQ(OrientationBin(-kPi / 4 - 0.01, 8), 5);  // 3pi/4 - 0.01
  EXPECT_EQ(OrientationBin(7 * kPi + 0.1, 8), 0);
  EXPECT_EQ(OrientationBin(-7 * kPi + 0.1, 8), 0);
  for (double a : {-3.0, -1.0, 0.0, 0.5, 3.1, 10.0}) EXPECT_EQ(OrientationBin(a, 1), 0);
}

TEST(OrientationBin, BinBorders) {
  for (int bins = 1; bins <= 32; ++bins) {
    for (int k = 0; k < bins; ++k) {
      const double border = k * kPi / bins;
      EXPECT_EQ(OrientationBin(border, bins), k) << bins << " " << k;
      EXPECT_EQ(OrientationBin(border + 1e-9, bins), k) << bins << " " << k;
      EXPECT_EQ(OrientationBin(border - 1e-9, bins), (k + bins - 1) % bins) << bins << " " << k;
      // Bin centres are stable under any multiple of pi.
      for (int m = -3; m <= 3; ++m) {
        EXPECT_EQ(OrientationBin((k + 0.5) * kPi / bins + m * kPi, bins), k) << bins << " " << k;
      }
    }
  }
}

TEST(OrientationBin, RandomAnglesSatisfyDefinition) {
  std::mt19937 rng(testing::TestSeed());
  std::uniform_real_distribution<double> angle(-20.0, 20.0);
  for (int i = 0; i < 20000; ++i) {
    const int bins = 1 + static_cast<int>(rng() % 16);
    const double a = angle(rng);
    const int b = OrientationBin(a, bins);
    ASSERT_GE(b, 0);
    ASSERT_LT(b, bins);
    const long double pi = std::numbers::pi_v<long double>;
    long double w = std::fmod(static_cast<long double>(a), pi);
    if (w < 0) w += pi;
    const long double width = pi / bins;
    EXPECT_LE(b * width, w + 1e-12L) << a << " " << bins;
    EXPECT_LT(w, (b + 1) * width + 1e-12L) << a << " " << bins;
  }
}

TEST(OrientationBin, BadInputThrows) {
  ExpectThrowsMentioning([] { OrientationBin(0.0, 0); }, "bins");
  ExpectThrowsMentioning([] { OrientationBin(0.0, 256); }, "bins");
  ExpectThrowsMentioning([] { OrientationBin(std::nan(""), 8); }, "gradient_angle");
  ExpectThrowsMentioning([] { OrientationBin(std::numeric_limits<double>::infinity(), 8); },
                         "gradient_angle");
}

// ---------------------------------------------------------------- FeatureOptions

TEST(FeatureOptions, ValidationNamesTheField) {
  EXPECT_TRUE(FeatureOptions{}.IsValid());
  const std::vector<std::pair<std::function<void(FeatureOptions&)>, std::string>> cases = {
      {[](FeatureOptions& o) { o.orientation_bins = 0; }, "orientation_bins"},
      {[](FeatureOptions& o) { o.orientation_bins = 256; }, "orientation_bins"},
      {[](FeatureOptions& o) { o.orientation_tolerance_bins = -1; }, "orientation_tolerance_bins"},
      {[](FeatureOptions& o) { o.blur_sigma = -0.5; }, "blur_sigma"},
      {[](FeatureOptions& o) { o.blur_sigma = std::nan(""); }, "blur_sigma"},
      {[](FeatureOptions& o) { o.canny_low = -1; }, "canny_low"},
      {[](FeatureOptions& o) { o.canny_high = 10; }, "canny_high"},
      {[](FeatureOptions& o) { o.mask_dilation = -1; }, "mask_dilation"},
      {[](FeatureOptions& o) { o.mask_dilation = 4; }, "mask_dilation"},
      {[](FeatureOptions& o) { o.dt_truncation = 0; }, "dt_truncation"},
      {[](FeatureOptions& o) { o.dt_truncation = std::numeric_limits<float>::infinity(); },
       "dt_truncation"},
  };
  for (const auto& [mutate, field] : cases) {
    FeatureOptions o;
    mutate(o);
    std::string why;
    EXPECT_FALSE(o.IsValid(&why)) << field;
    EXPECT_THAT(why, ::testing::HasSubstr(field));
    EXPECT_FALSE(o.IsValid());
  }
  FeatureOptions ok;
  ok.mask_dilation = 0;
  ok.blur_sigma = 0;
  ok.orientation_tolerance_bins = 0;
  EXPECT_TRUE(ok.IsValid());
}

// ---------------------------------------------------------------- EdgeMapFromPoints

TEST(EdgeMapFromPoints, SortsRowMajorAndIndexesRows) {
  const cv::Rect roi(-5, 10, 20, 6);
  const std::vector<EdgePoint> in = {{3, 15, 2, 0}, {-5, 10, 0, 0}, {14, 10, 7, 0},
                                     {0, 12, 5, 0}, {-1, 12, 1, 0}, {3, 15, 6, 0}};
  const EdgeMap map = EdgeMapFromPoints(in, roi, 8);
  EXPECT_EQ(map.roi, roi);
  EXPECT_EQ(map.orientation_bins, 8);
  const std::vector<EdgePoint> expected = {{-5, 10, 0, 0}, {14, 10, 7, 0}, {-1, 12, 1, 0},
                                           {0, 12, 5, 0},  {3, 15, 2, 0},  {3, 15, 6, 0}};
  EXPECT_EQ(map.points, expected);
  EXPECT_EQ(map.row_begin, (std::vector<int>{0, 2, 2, 4, 4, 4, 6}));
  EXPECT_EQ(map.bins(5, 8), 2);  // the first of the two points at (3, 15)
  EXPECT_EQ(map.bins(0, 0), 0);
  EXPECT_EQ(map.bins(1, 0), kNoEdge);
  EXPECT_EQ(cv::countNonZero(map.bins != kNoEdge), 5);
}

TEST(EdgeMapFromPoints, BadInputThrows) {
  const cv::Rect roi(0, 0, 10, 10);
  ExpectThrowsMentioning([&] { EdgeMapFromPoints({{10, 0, 0, 0}}, roi, 8); }, "points");
  ExpectThrowsMentioning([&] { EdgeMapFromPoints({{0, -1, 0, 0}}, roi, 8); }, "points");
  ExpectThrowsMentioning([&] { EdgeMapFromPoints({{0, 0, 8, 0}}, roi, 8); }, "bin");
  ExpectThrowsMentioning([&] { EdgeMapFromPoints({}, cv::Rect(0, 0, 0, 5), 8); }, "roi");
  ExpectThrowsMentioning([&] { EdgeMapFromPoints({}, roi, 0); }, "orientation_bins");
}

// ---------------------------------------------------------------- distance transform

TEST(OrientedDistanceTransform, EqualsBruteForce) {
  std::mt19937 rng(testing::TestSeed());
  int configs = 0;
  for (int bins : {1, 3, 8, 12}) {
    for (int tol : {0, 1, 2, 7}) {
      for (float trunc : {4.5f, 30.f, 1000.f}) {
        ++configs;
        const cv::Rect roi(static_cast<int>(rng() % 41) - 20, static_cast<int>(rng() % 41) - 20,
                           20 + static_cast<int>(rng() % 41), 15 + static_cast<int>(rng() % 36));
        const int n = static_cast<int>(rng() % 41);
        std::vector<EdgePoint> pts;
        for (int i = 0; i < n; ++i) {
          EdgePoint p;
          p.x = static_cast<std::int16_t>(roi.x + static_cast<int>(rng() % roi.width));
          p.y = static_cast<std::int16_t>(roi.y + static_cast<int>(rng() % roi.height));
          p.bin = static_cast<std::uint8_t>(rng() % bins);
          pts.push_back(p);
        }
        const auto dt =
            OrientedDistanceTransform::Compute(EdgeMapFromPoints(pts, roi, bins), tol, trunc);
        ASSERT_FALSE(dt.empty());
        EXPECT_EQ(dt.roi(), roi);
        EXPECT_EQ(dt.bins(), bins);
        EXPECT_EQ(dt.truncation(), trunc);
        int mismatches = 0;
        for (int c = -1; c < bins; ++c) {
          const cv::Mat1f& img = c < 0 ? dt.Combined() : dt.Channel(c);
          ASSERT_EQ(img.size(), roi.size());
          for (int r = 0; r < roi.height; ++r) {
            for (int col = 0; col < roi.width; ++col) {
              const int x = roi.x + col, y = roi.y + r;
              const float expected = BruteForceDt(pts, x, y, c, bins, tol, trunc);
              const float at = c < 0 ? dt.AtAny(x, y) : dt.At(x, y, c);
              if (std::abs(img(r, col) - expected) > 1e-4f || at != img(r, col)) {
                if (++mismatches <= 5) {
                  ADD_FAILURE() << "bins " << bins << " tol " << tol << " trunc " << trunc
                                << " channel " << c << " pixel (" << x << ", " << y << "): image "
                                << img(r, col) << " At " << at << " brute force " << expected;
                }
              }
            }
          }
          // Outside the roi: truncation.
          const int cc = std::max(c, 0);
          EXPECT_EQ(dt.At(roi.x - 1, roi.y, cc), trunc);
          EXPECT_EQ(dt.At(roi.x + roi.width, roi.y, cc), trunc);
          EXPECT_EQ(dt.At(roi.x, roi.y - 1, cc), trunc);
          EXPECT_EQ(dt.At(roi.x, roi.y + roi.height, cc), trunc);
          EXPECT_EQ(dt.AtAny(roi.x - 1000, roi.y + 1000), trunc);
        }
        EXPECT_EQ(mismatches, 0);
      }
    }
  }
  EXPECT_EQ(configs, 48);
}

// The transform's values are those of OpenCV's exact Euclidean transform
// (DIST_L2, DIST_MASK_PRECISE) of the channel's points, clamped, to the bit:
// thin and wide regions, empty rows and columns, one point, dense points.
TEST(OrientedDistanceTransform, EqualsOpenCvsExactTransformToTheBit) {
  std::mt19937 rng(testing::TestSeed());
  const std::vector<cv::Size> sizes = {{1, 1}, {1, 40}, {57, 1}, {37, 53}, {120, 90}, {90, 200}, {300, 260}};
  for (const cv::Size size : sizes) {
    for (int density : {0, 1, 30, 300, 3000}) {
      const cv::Rect roi(-7, 11, size.width, size.height);
      std::vector<EdgePoint> pts;
      const int n = density == 0 ? 1 : std::max(1, size.area() * density / 100000);
      for (int i = 0; i < n; ++i) {
        // Clustered in a band for some sizes so that whole rows and columns stay empty.
        const int w = density == 30 ? std::max(1, size.width / 3) : size.width;
        pts.push_back({static_cast<std::int16_t>(roi.x + static_cast<int>(rng() % w)),
                       static_cast<std::int16_t>(roi.y + static_cast<int>(rng() % size.height)),
                       static_cast<std::uint8_t>(rng() % 4), 0});
      }
      const float trunc = density == 3000 ? 2.5f : 1000.f;
      const auto dt = OrientedDistanceTransform::Compute(EdgeMapFromPoints(pts, roi, 4), 1, trunc);
      for (int c = 0; c < 4; ++c) {
        cv::Mat1b source(size, 255);
        bool any = false;
        for (const EdgePoint& p : pts) {
          const int d = std::abs(p.bin - c) % 4;
          if (std::min(d, 4 - d) > 1) continue;
          source(p.y - roi.y, p.x - roi.x) = 0;
          any = true;
        }
        cv::Mat1f reference(size, trunc);
        if (any) {
          cv::Mat1f distance;
          cv::distanceTransform(source, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
          cv::min(distance, trunc, reference);
        }
        int mismatches = 0;
        for (int r = 0; r < size.height; ++r)
          for (int col = 0; col < size.width; ++col)
            if (dt.Channel(c)(r, col) != reference(r, col) && ++mismatches <= 3)
              ADD_FAILURE() << "size " << size << " points " << n << " channel " << c << " pixel (" << col << ", "
                            << r << "): " << dt.Channel(c)(r, col) << " against OpenCV's " << reference(r, col);
        EXPECT_EQ(mismatches, 0);
      }
    }
  }
}

TEST(OrientedDistanceTransform, ToleranceSpreadsToNeighbouringBinsCyclically) {
  // A single point of bin 0 with 8 bins and tolerance 1 enters channels 7, 0, 1.
  const cv::Rect roi(0, 0, 9, 9);
  const auto dt = OrientedDistanceTransform::Compute(EdgeMapFromPoints({{4, 4, 0, 0}}, roi, 8), 1, 30.f);
  for (int c = 0; c < 8; ++c) {
    const bool near = (c == 0 || c == 1 || c == 7);
    EXPECT_EQ(dt.At(4, 4, c), near ? 0.f : 30.f) << c;
    EXPECT_FLOAT_EQ(dt.At(7, 8, c), near ? 5.f : 30.f) << c;
  }
  EXPECT_FLOAT_EQ(dt.AtAny(0, 1), 5.f);
  const auto strict =
      OrientedDistanceTransform::Compute(EdgeMapFromPoints({{4, 4, 0, 0}}, roi, 8), 0, 30.f);
  EXPECT_EQ(strict.At(4, 4, 0), 0.f);
  EXPECT_EQ(strict.At(4, 4, 1), 30.f);
  EXPECT_EQ(strict.At(4, 4, 7), 30.f);
}

TEST(OrientedDistanceTransform, CopiesShareValidData) {
  const cv::Rect roi(3, 4, 12, 10);
  OrientedDistanceTransform copy;
  EXPECT_TRUE(copy.empty());
  {
    const auto dt =
        OrientedDistanceTransform::Compute(EdgeMapFromPoints({{5, 6, 2, 0}}, roi, 4), 0, 30.f);
    copy = dt;
  }
  EXPECT_FALSE(copy.empty());
  EXPECT_FLOAT_EQ(copy.At(8, 10, 2), 5.f);
  EXPECT_FLOAT_EQ(copy.Channel(2)(10 - 4, 8 - 3), 5.f);
  EXPECT_THROW(copy.Channel(4), std::out_of_range);
  EXPECT_THROW(copy.Channel(-1), std::out_of_range);
}

TEST(OrientedDistanceTransform, BadInputThrows) {
  const EdgeMap edges = EdgeMapFromPoints({{1, 1, 0, 0}}, cv::Rect(0, 0, 5, 5), 8);
  ExpectThrowsMentioning([&] { OrientedDistanceTransform::Compute(edges, -1, 30.f); },
                         "orientation_tolerance_bins");
  ExpectThrowsMentioning([&] { OrientedDistanceTransform::Compute(edges, 1, 0.f); }, "truncation");
  ExpectThrowsMentioning([&] { OrientedDistanceTransform::Compute(edges, 1, std::nanf("")); },
                         "truncation");
  EdgeMap bad = edges;
  bad.points.push_back({7, 1, 0, 0});
  ExpectThrowsMentioning([&] { OrientedDistanceTransform::Compute(bad, 1, 30.f); }, "points");
  bad = edges;
  bad.points[0].bin = 8;
  ExpectThrowsMentioning([&] { OrientedDistanceTransform::Compute(bad, 1, 30.f); }, "points");
  bad = edges;
  bad.roi = cv::Rect();
  ExpectThrowsMentioning([&] { OrientedDistanceTransform::Compute(bad, 1, 30.f); }, "roi");
}

// ---------------------------------------------------------------- ExtractEdges

// Distance of pixel centre (u, v) to the boundary of the box [x0, x1] x [y0, y1].
double DistanceToBoxBoundary(double u, double v, double x0, double y0, double x1, double y1) {
  if (u >= x0 && u <= x1 && v >= y0 && v <= y1) {
    return std::min({u - x0, x1 - u, v - y0, y1 - v});
  }
  const double du = std::max({x0 - u, 0.0, u - x1});
  const double dv = std::max({y0 - v, 0.0, v - y1});
  return std::hypot(du, dv);
}

// Filled rectangle: pixels [40, 109] x [30, 89] of a 160x120 image.
cv::Mat1b RectangleImage() {
  cv::Mat1b img(120, 160, static_cast<std::uint8_t>(50));
  cv::rectangle(img, cv::Point(40, 30), cv::Point(109, 89), cv::Scalar(200), cv::FILLED);
  return img;
}

TEST(ExtractEdges, RectangleEdgesOnBoundaryWithSideOrientations) {
  const cv::Mat1b img = RectangleImage();
  const cv::Rect roi(37, 21, img.cols, img.rows);
  FeatureOptions options;  // 8 bins
  const EdgeMap map = ExtractEdges(img, cv::Mat(), roi, options);
  ExpectConsistent(map);
  EXPECT_EQ(map.roi, roi);
  ASSERT_FALSE(map.points.empty());
  // Rows/columns of each side (away from the corners) that carry an edge pixel.
  std::set<int> left, right, top, bottom;
  for (const EdgePoint& p : map.points) {
    const int u = p.x - roi.x, v = p.y - roi.y;
    // The pixel boundary of the filled region is at 39.5 / 109.5 / 29.5 / 89.5.
    EXPECT_LE(DistanceToBoxBoundary(u, v, 39.5, 29.5, 109.5, 89.5), 1.0) << u << " " << v;
    const bool mid_v = v >= 34 && v <= 85, mid_u = u >= 44 && u <= 105;
    if (mid_v && u <= 41) {
      EXPECT_EQ(p.bin, 0) << "left side " << u << " " << v;
      left.insert(v);
    } else if (mid_v && u >= 108) {
      EXPECT_EQ(p.bin, 0) << "right side " << u << " " << v;
      right.insert(v);
    } else if (mid_u && v <= 31) {
      EXPECT_EQ(p.bin, 4) << "top side " << u << " " << v;
      top.insert(u);
    } else if (mid_u && v >= 88) {
      EXPECT_EQ(p.bin, 4) << "bottom side " << u << " " << v;
      bottom.insert(u);
    }
  }
  EXPECT_EQ(left.size(), 52u);
  EXPECT_EQ(right.size(), 52u);
  EXPECT_EQ(top.size(), 62u);
  EXPECT_EQ(bottom.size(), 62u);
}

TEST(ExtractEdges, MaskIsDilatedAndApplied) {
  const cv::Mat1b img = RectangleImage();
  const cv::Rect roi(0, 0, img.cols, img.rows);
  // Foreground = the left 3/4 of the rectangle (a silhouette that does not
  // cover the right side).
  cv::Mat1b fg(img.size(), static_cast<std::uint8_t>(0));
  cv::rectangle(fg, cv::Point(40, 30), cv::Point(90, 89), cv::Scalar(255), cv::FILLED);
  FeatureOptions options;
  const EdgeMap all = ExtractEdges(img, cv::Mat(), roi, options);
  size_t undilated = 0;
  for (int dilation : {0, 1, 3, 5}) {
    options.mask_dilation = dilation;
    const EdgeMap masked = ExtractEdges(img, fg, roi, options);
    ExpectConsistent(masked);
    // Expected: the unmasked edges where some foreground pixel lies within
    // the (dilation x dilation) square.
    const int h = dilation / 2;
    std::vector<EdgePoint> expected;
    for (const EdgePoint& p : all.points) {
      bool keep = false;
      for (int dv = -h; dv <= h && !keep; ++dv) {
        for (int du = -h; du <= h && !keep; ++du) {
          const int u = p.x + du, v = p.y + dv;
          keep = u >= 0 && v >= 0 && u < fg.cols && v < fg.rows && fg(v, u) != 0;
        }
      }
      if (keep) expected.push_back(p);
    }
    EXPECT_EQ(masked.points, expected) << "dilation " << dilation;
    EXPECT_LT(masked.points.size(), all.points.size());
    EXPECT_GT(masked.points.size(), 50u);
    for (const EdgePoint& p : masked.points) EXPECT_LE(p.x, 90 + h) << "dilation " << dilation;
    if (dilation == 0) undilated = masked.points.size();
    // The left side's edge pixels straddle the silhouette border, so the
    // dilation keeps more of them.
    if (dilation == 3) {
      EXPECT_GT(masked.points.size(), undilated + 20);
    }
  }
}

// Index of the segment of polygon `poly` nearest to (u, v), and the distance.
std::pair<int, double> NearestSide(const std::vector<cv::Point2d>& poly, double u, double v) {
  int best = -1;
  double best_d = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < poly.size(); ++i) {
    const cv::Point2d a = poly[i], b = poly[(i + 1) % poly.size()];
    const cv::Point2d ab = b - a, ap = cv::Point2d(u, v) - a;
    const double t = std::clamp(ap.dot(ab) / ab.dot(ab), 0.0, 1.0);
    const double d = cv::norm(ap - t * ab);
    if (d < best_d) {
      best_d = d;
      best = static_cast<int>(i);
    }
  }
  return {best, best_d};
}

TEST(ExtractEdges, RotatedRectangleSidesInExpectedBins) {
  // Sides with normals at the centres of bins (11.25 deg -> bin 0, 101.25 deg -> bin 4).
  cv::Mat1b img(140, 160, static_cast<std::uint8_t>(40));
  const cv::RotatedRect rr(cv::Point2f(80.3f, 70.6f), cv::Size2f(80, 60), 11.25f);
  cv::Point2f corners[4];
  rr.points(corners);
  std::vector<cv::Point2d> poly;
  std::vector<cv::Point> fixed;
  for (const cv::Point2f& c : corners) {
    poly.emplace_back(c.x, c.y);
    fixed.emplace_back(cvRound(c.x * 16), cvRound(c.y * 16));
  }
  cv::fillConvexPoly(img, fixed, cv::Scalar(210), cv::LINE_AA, 4);
  // Anti-aliasing grows the rendered rectangle by `grow` on every side; find
  // it from the rendered area (80 + 2 g) (60 + 2 g).
  double area = 0;
  for (int r = 0; r < img.rows; ++r) {
    for (int c = 0; c < img.cols; ++c) area += (img(r, c) - 40.0) / (210.0 - 40.0);
  }
  const double grow = (-140.0 + std::sqrt(140.0 * 140.0 - 4.0 * (4800.0 - area))) / 4.0;
  ASSERT_LT(std::abs(grow), 1.0);
  std::vector<cv::Point2f> contour(corners, corners + 4);
  const EdgeMap map = ExtractEdges(img, cv::Mat(), cv::Rect(0, 0, img.cols, img.rows), {});
  ExpectConsistent(map);
  int counted = 0, exact = 0;
  std::vector<int> per_side(4, 0);
  for (const EdgePoint& p : map.points) {
    const auto [side, d] = NearestSide(poly, p.x, p.y);
    // Distance to the rendered boundary (pointPolygonTest is positive inside).
    const double outside = -cv::pointPolygonTest(contour, cv::Point2f(p.x, p.y), true);
    EXPECT_LE(std::abs(outside - grow), 1.0) << p.x << " " << p.y << " grow " << grow;
    const cv::Point2d a = poly[side], b = poly[(side + 1) % 4];
    // Skip points within 4 px of a corner.
    if (cv::norm(cv::Point2d(p.x, p.y) - a) < 4 || cv::norm(cv::Point2d(p.x, p.y) - b) < 4) continue;
    const double normal = std::atan2(b.x - a.x, -(b.y - a.y));  // perpendicular to the side
    const int expected = OrientationBin(normal, 8);
    EXPECT_TRUE(expected == 0 || expected == 4);
    EXPECT_LE(CyclicBinDistance(p.bin, expected, 8), 1) << p.x << " " << p.y;
    ++counted;
    ++per_side[side];
    exact += (p.bin == expected);
  }
  for (int s = 0; s < 4; ++s) EXPECT_GE(per_side[s], 45) << "side " << s;
  EXPECT_GE(exact, 0.95 * counted) << exact << " of " << counted;
}

TEST(ExtractEdges, DiscEdgesOnCircleWithRadialOrientation) {
  cv::Mat3b img(120, 140, cv::Vec3b(30, 60, 90));
  const cv::Point2d centre(70.4, 58.7);
  const double radius = 30;
  cv::circle(img, cv::Point(cvRound(centre.x * 16), cvRound(centre.y * 16)), cvRound(radius * 16),
             cv::Scalar(200, 180, 220), cv::FILLED, cv::LINE_AA, 4);
  // Radius of the disc as rendered (anti-aliasing widens it), from its area.
  cv::Mat1b grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  const double bg = grey(0, 0), fg = grey(cvRound(centre.y), cvRound(centre.x));
  double area = 0;
  for (int r = 0; r < grey.rows; ++r) {
    for (int c = 0; c < grey.cols; ++c) area += (grey(r, c) - bg) / (fg - bg);
  }
  const double rendered = std::sqrt(area / kPi);
  ASSERT_NEAR(rendered, radius, 1.0);
  const cv::Rect roi(-10, 5, img.cols, img.rows);
  const EdgeMap map = ExtractEdges(img, cv::Mat(), roi, {});
  ExpectConsistent(map);
  ASSERT_GE(map.points.size(), static_cast<size_t>(0.9 * 2 * kPi * radius));
  int exact = 0;
  for (const EdgePoint& p : map.points) {
    const double u = p.x - roi.x - centre.x, v = p.y - roi.y - centre.y;
    EXPECT_NEAR(std::hypot(u, v), rendered, 1.0) << u << " " << v << " rendered " << rendered;
    const int expected = OrientationBin(std::atan2(v, u), 8);
    EXPECT_LE(CyclicBinDistance(p.bin, expected, 8), 1) << u << " " << v;
    exact += (p.bin == expected);
  }
  EXPECT_GE(exact, 0.75 * map.points.size());
}

TEST(ExtractEdges, ColourAndGreyAgree) {
  const cv::Mat1b grey = RectangleImage();
  cv::Mat3b colour;
  cv::cvtColor(grey, colour, cv::COLOR_GRAY2BGR);
  const cv::Rect roi(5, 6, grey.cols, grey.rows);
  const EdgeMap a = ExtractEdges(grey, cv::Mat(), roi, {});
  const EdgeMap b = ExtractEdges(colour, cv::Mat(), roi, {});
  EXPECT_FALSE(a.points.empty());
  EXPECT_EQ(a.points, b.points);
}

TEST(ExtractEdges, UniformImageHasNoEdges) {
  const cv::Mat1b img(50, 60, static_cast<std::uint8_t>(128));
  const EdgeMap map = ExtractEdges(img, cv::Mat(), cv::Rect(0, 0, 60, 50), {});
  ExpectConsistent(map);
  EXPECT_TRUE(map.points.empty());
}

TEST(ExtractEdges, OrientationBinsOption) {
  FeatureOptions options;
  options.orientation_bins = 4;
  const cv::Mat1b img = RectangleImage();
  const EdgeMap map = ExtractEdges(img, cv::Mat(), cv::Rect(0, 0, img.cols, img.rows), options);
  ExpectConsistent(map);
  EXPECT_EQ(map.orientation_bins, 4);
  std::set<int> bins;
  for (const EdgePoint& p : map.points) {
    if (p.x >= 44 && p.x <= 105) bins.insert(p.bin);  // top and bottom sides only
  }
  EXPECT_EQ(bins, std::set<int>{2});
}

TEST(ExtractEdges, BadInputThrows) {
  const cv::Mat1b img = RectangleImage();
  const cv::Rect roi(0, 0, img.cols, img.rows);
  const FeatureOptions ok;
  ExpectThrowsMentioning([&] { ExtractEdges(cv::Mat(), cv::Mat(), roi, ok); }, "image");
  ExpectThrowsMentioning(
      [&] { ExtractEdges(cv::Mat(img.size(), CV_16UC1, cv::Scalar(0)), cv::Mat(), roi, ok); }, "image");
  ExpectThrowsMentioning(
      [&] { ExtractEdges(cv::Mat(img.size(), CV_32FC1, cv::Scalar(0)), cv::Mat(), roi, ok); }, "image");
  ExpectThrowsMentioning([&] { ExtractEdges(img, cv::Mat(), cv::Rect(0, 0, 10, 10), ok); }, "roi");
  ExpectThrowsMentioning([&] { ExtractEdges(img, cv::Mat(), cv::Rect(32760, 0, img.cols, img.rows), ok); },
                         "roi");
  ExpectThrowsMentioning([&] { ExtractEdges(img, cv::Mat1b(10, 10), roi, ok); }, "foreground");
  ExpectThrowsMentioning(
      [&] { ExtractEdges(img, cv::Mat(img.size(), CV_8UC3, cv::Scalar(0)), roi, ok); }, "foreground");
  FeatureOptions bad;
  bad.canny_high = 1;
  ExpectThrowsMentioning([&] { ExtractEdges(img, cv::Mat(), roi, bad); }, "canny_high");
}

}  // namespace
}  // namespace mvpose::exemplar
