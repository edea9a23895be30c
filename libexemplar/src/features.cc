// Oriented edge extraction and multi-feature distance transforms,
// method/mvpose.md §1 items 7-8, method/exemplar.md §4 (E1).
#include "mvpose/exemplar/features.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace mvpose::exemplar {
namespace {

constexpr double kPi = std::numbers::pi;

void CheckBins(int bins, const char* name) {
  if (bins < 1 || bins > kMaxOrientationBins) {
    throw std::invalid_argument(std::string(name) + " must be in [1, " +
                                std::to_string(kMaxOrientationBins) + "], got " +
                                std::to_string(bins));
  }
}

// EdgePoint stores int16 coordinates.
bool RoiFitsInt16(const cv::Rect& roi) {
  constexpr long kMin = std::numeric_limits<std::int16_t>::min();
  constexpr long kMax = std::numeric_limits<std::int16_t>::max();
  return roi.x >= kMin && roi.y >= kMin && static_cast<long>(roi.x) + roi.width - 1 <= kMax &&
         static_cast<long>(roi.y) + roi.height - 1 <= kMax;
}

std::string RectString(const cv::Rect& r) {
  return "(" + std::to_string(r.x) + ", " + std::to_string(r.y) + ", " + std::to_string(r.width) +
         "x" + std::to_string(r.height) + ")";
}

void FillRowIndex(EdgeMap* map) {
  map->row_begin.assign(static_cast<std::size_t>(map->roi.height) + 1, 0);
  // Counting sort offsets: points are already row-major.
  for (const EdgePoint& p : map->points) ++map->row_begin[p.y - map->roi.y + 1];
  for (int r = 0; r < map->roi.height; ++r) map->row_begin[r + 1] += map->row_begin[r];
}

// Squared Euclidean distance transform of the marked pixels of a w x h
// grid (source[y * w + x] != 0), exact in integers: a distance along each
// column, then per row the lower envelope of the parabolas (x - x')^2 +
// g(x') (Felzenszwalb and Huttenlocher). kFar where no pixel is marked.
// *out is resized to w * h. Scratch vectors are reused between calls.
constexpr std::int64_t kFar = std::numeric_limits<std::int64_t>::max();

struct EdtScratch {
  std::vector<std::int64_t> column;      // w * h squared column distances
  std::vector<int> v;                    // envelope parabola positions
  std::vector<double> z;                 // envelope boundaries
};

void SquaredDistanceTransform(const std::vector<std::uint8_t>& source, int w, int h, EdtScratch* s,
                              std::vector<std::int64_t>* out) {
  std::vector<std::int64_t>& g = s->column;
  g.assign(static_cast<std::size_t>(w) * h, kFar);
  for (int x = 0; x < w; ++x) {
    int last = -1;  // row of the nearest marked pixel above (or at) y
    for (int y = 0; y < h; ++y) {
      if (source[static_cast<std::size_t>(y) * w + x]) last = y;
      if (last >= 0) g[static_cast<std::size_t>(y) * w + x] = static_cast<std::int64_t>(y - last) * (y - last);
    }
    last = -1;
    for (int y = h - 1; y >= 0; --y) {
      if (source[static_cast<std::size_t>(y) * w + x]) last = y;
      if (last >= 0) {
        const std::int64_t d = static_cast<std::int64_t>(last - y) * (last - y);
        std::int64_t& cell = g[static_cast<std::size_t>(y) * w + x];
        cell = std::min(cell, d);
      }
    }
  }
  out->assign(static_cast<std::size_t>(w) * h, kFar);
  s->v.resize(static_cast<std::size_t>(w));
  s->z.resize(static_cast<std::size_t>(w) + 1);
  for (int y = 0; y < h; ++y) {
    const std::int64_t* f = g.data() + static_cast<std::size_t>(y) * w;
    std::int64_t* d = out->data() + static_cast<std::size_t>(y) * w;
    int k = -1;
    for (int q = 0; q < w; ++q) {
      if (f[q] == kFar) continue;
      const double fq = static_cast<double>(f[q]) + static_cast<double>(q) * q;
      double sq = -std::numeric_limits<double>::infinity();
      while (k >= 0) {
        const int p = s->v[k];
        sq = (fq - (static_cast<double>(f[p]) + static_cast<double>(p) * p)) / (2.0 * (q - p));
        if (sq > s->z[k]) break;
        --k;
      }
      if (k < 0) sq = -std::numeric_limits<double>::infinity();
      ++k;
      s->v[k] = q;
      s->z[k] = sq;
      s->z[k + 1] = std::numeric_limits<double>::infinity();
    }
    if (k < 0) continue;  // no marked pixel in any column reaching this row
    for (int q = 0, j = 0; q < w; ++q) {
      while (s->z[j + 1] < q) ++j;
      const int p = s->v[j];
      d[q] = static_cast<std::int64_t>(q - p) * (q - p) + f[p];
    }
  }
}

}  // namespace

bool FeatureOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (orientation_bins < 1 || orientation_bins > kMaxOrientationBins) {
    return fail("orientation_bins must be in [1, " + std::to_string(kMaxOrientationBins) + "]");
  }
  if (orientation_tolerance_bins < 0) return fail("orientation_tolerance_bins must be >= 0");
  if (!std::isfinite(blur_sigma) || blur_sigma < 0) {
    return fail("blur_sigma must be finite and >= 0");
  }
  if (!std::isfinite(canny_low) || canny_low < 0) return fail("canny_low must be finite and >= 0");
  if (!std::isfinite(canny_high) || canny_high < canny_low) {
    return fail("canny_high must be finite and >= canny_low");
  }
  if (mask_dilation < 0 || (mask_dilation > 0 && mask_dilation % 2 == 0)) {
    return fail("mask_dilation must be 0 or odd and positive");
  }
  if (!std::isfinite(dt_truncation) || !(dt_truncation > 0)) {
    return fail("dt_truncation must be finite and > 0");
  }
  return true;
}

int OrientationBin(double gradient_angle, int bins) {
  CheckBins(bins, "OrientationBin: bins");
  if (!std::isfinite(gradient_angle)) {
    throw std::invalid_argument("OrientationBin: gradient_angle must be finite");
  }
  double a = std::fmod(gradient_angle, kPi);  // (-pi, pi)
  if (a < 0) a += kPi;
  int b = static_cast<int>(std::floor(a * bins / kPi));
  // Make the borders exactly the doubles k * pi / bins despite rounding in the division.
  if (b > 0 && a < b * kPi / bins) --b;
  if (b + 1 < bins && a >= (b + 1) * kPi / bins) ++b;
  // a == pi only for tiny negative angles rounded up; they belong to the last bin.
  return std::clamp(b, 0, bins - 1);
}

EdgeMap ExtractEdges(const cv::Mat& image, const cv::Mat& foreground, const cv::Rect& roi,
                     const FeatureOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("ExtractEdges: options: " + why);
  if (image.empty() || (image.type() != CV_8UC1 && image.type() != CV_8UC3)) {
    throw std::invalid_argument("ExtractEdges: image must be a non-empty 8UC1 or 8UC3 Mat");
  }
  if (roi.width <= 0 || roi.height <= 0 || image.cols != roi.width || image.rows != roi.height) {
    throw std::invalid_argument("ExtractEdges: roi " + RectString(roi) +
                                " must be non-empty and have the size of image (" +
                                std::to_string(image.cols) + "x" + std::to_string(image.rows) + ")");
  }
  if (!RoiFitsInt16(roi)) {
    throw std::invalid_argument("ExtractEdges: roi " + RectString(roi) +
                                " must lie within the int16 range of EdgePoint");
  }
  if (!foreground.empty() &&
      (foreground.type() != CV_8UC1 || foreground.size() != image.size())) {
    throw std::invalid_argument(
        "ExtractEdges: foreground must be empty or an 8UC1 Mat of the size of image");
  }

  cv::Mat grey;
  if (image.channels() == 3) {
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  } else {
    grey = image;
  }
  cv::Mat blurred;
  if (options.blur_sigma > 0) {
    cv::GaussianBlur(grey, blurred, cv::Size(0, 0), options.blur_sigma, options.blur_sigma,
                     cv::BORDER_REPLICATE);
  } else {
    blurred = grey;
  }
  // One gradient serves both Canny and the orientations, so that they agree.
  cv::Mat dx, dy;
  cv::Sobel(blurred, dx, CV_16S, 1, 0, 3, 1, 0, cv::BORDER_REPLICATE);
  cv::Sobel(blurred, dy, CV_16S, 0, 1, 3, 1, 0, cv::BORDER_REPLICATE);
  cv::Mat1b edges;
  cv::Canny(dx, dy, edges, options.canny_low, options.canny_high, /*L2gradient=*/true);

  cv::Mat1b mask;
  if (!foreground.empty()) {
    if (options.mask_dilation > 1) {
      const cv::Mat kernel = cv::getStructuringElement(
          cv::MORPH_RECT, cv::Size(options.mask_dilation, options.mask_dilation));
      cv::dilate(foreground, mask, kernel);
    } else {
      mask = foreground;
    }
  }

  EdgeMap map;
  map.roi = roi;
  map.orientation_bins = options.orientation_bins;
  map.bins = cv::Mat1b(roi.size(), kNoEdge);
  map.row_begin.assign(static_cast<std::size_t>(roi.height) + 1, 0);
  for (int r = 0; r < roi.height; ++r) {
    const std::uint8_t* e = edges.ptr<std::uint8_t>(r);
    const std::uint8_t* m = mask.empty() ? nullptr : mask.ptr<std::uint8_t>(r);
    const std::int16_t* gx = dx.ptr<std::int16_t>(r);
    const std::int16_t* gy = dy.ptr<std::int16_t>(r);
    std::uint8_t* out = map.bins.ptr<std::uint8_t>(r);
    for (int c = 0; c < roi.width; ++c) {
      if (e[c] == 0 || (m != nullptr && m[c] == 0)) continue;
      const int bin = OrientationBin(std::atan2(static_cast<double>(gy[c]), static_cast<double>(gx[c])),
                                     options.orientation_bins);
      out[c] = static_cast<std::uint8_t>(bin);
      EdgePoint p;
      p.x = static_cast<std::int16_t>(roi.x + c);
      p.y = static_cast<std::int16_t>(roi.y + r);
      p.bin = static_cast<std::uint8_t>(bin);
      map.points.push_back(p);
    }
    map.row_begin[r + 1] = static_cast<int>(map.points.size());
  }
  return map;
}

EdgeMap EdgeMapFromPoints(const std::vector<EdgePoint>& points, const cv::Rect& roi,
                          int orientation_bins) {
  CheckBins(orientation_bins, "EdgeMapFromPoints: orientation_bins");
  if (roi.width <= 0 || roi.height <= 0) {
    throw std::invalid_argument("EdgeMapFromPoints: roi " + RectString(roi) + " must be non-empty");
  }
  for (const EdgePoint& p : points) {
    if (!roi.contains(cv::Point(p.x, p.y)) || p.bin >= orientation_bins) {
      throw std::invalid_argument("EdgeMapFromPoints: point (" + std::to_string(p.x) + ", " +
                                  std::to_string(p.y) + ", bin " + std::to_string(p.bin) +
                                  ") of points is outside roi " + RectString(roi) +
                                  " or has bin >= orientation_bins");
    }
  }
  EdgeMap map;
  map.roi = roi;
  map.orientation_bins = orientation_bins;
  map.points = points;
  std::stable_sort(map.points.begin(), map.points.end(), [](const EdgePoint& a, const EdgePoint& b) {
    return a.y != b.y ? a.y < b.y : a.x < b.x;
  });
  map.bins = cv::Mat1b(roi.size(), kNoEdge);
  for (const EdgePoint& p : map.points) {
    std::uint8_t& v = map.bins(p.y - roi.y, p.x - roi.x);
    if (v == kNoEdge) v = p.bin;
  }
  FillRowIndex(&map);
  return map;
}

OrientedDistanceTransform OrientedDistanceTransform::Compute(const EdgeMap& edges,
                                                             int orientation_tolerance_bins,
                                                             float truncation) {
  return ComputeFromPoints(edges.points, edges.roi, edges.orientation_bins,
                           orientation_tolerance_bins, truncation);
}

OrientedDistanceTransform OrientedDistanceTransform::ComputeFromPoints(
    std::span<const EdgePoint> points, const cv::Rect& roi, int bins, int tolerance_bins,
    float truncation) {
  CheckBins(bins, "OrientedDistanceTransform: edges.orientation_bins");
  if (roi.width <= 0 || roi.height <= 0) {
    throw std::invalid_argument("OrientedDistanceTransform: edges.roi " + RectString(roi) +
                                " must be non-empty");
  }
  if (tolerance_bins < 0) {
    throw std::invalid_argument("OrientedDistanceTransform: orientation_tolerance_bins must be >= 0");
  }
  if (!std::isfinite(truncation) || !(truncation > 0)) {
    throw std::invalid_argument("OrientedDistanceTransform: truncation must be finite and > 0");
  }
  // Bucket the points by bin (roi-relative coordinates).
  std::vector<std::vector<cv::Point>> by_bin(static_cast<std::size_t>(bins));
  for (const EdgePoint& p : points) {
    if (!roi.contains(cv::Point(p.x, p.y)) || p.bin >= bins) {
      throw std::invalid_argument("OrientedDistanceTransform: edges.points has point (" +
                                  std::to_string(p.x) + ", " + std::to_string(p.y) + ", bin " +
                                  std::to_string(p.bin) + ") outside roi " + RectString(roi) +
                                  " or with bin >= orientation_bins");
    }
    by_bin[p.bin].emplace_back(p.x - roi.x, p.y - roi.y);
  }

  OrientedDistanceTransform dt;
  dt.roi_ = roi;
  dt.bins_ = bins;
  dt.tolerance_bins_ = tolerance_bins;
  dt.truncation_ = truncation;
  const int h = roi.height;
  dt.storage_.create((bins + 1) * h, roi.width);
  dt.channels_.reserve(static_cast<std::size_t>(bins) + 1);
  for (int c = 0; c <= bins; ++c) dt.channels_.push_back(dt.storage_.rowRange(c * h, (c + 1) * h));

  // Bins feeding channel c: c - t .. c + t (cyclic), each once.
  const int span = std::min(2 * tolerance_bins + 1, bins);
  const int w = roi.width;
  std::vector<std::uint8_t> source(static_cast<std::size_t>(w) * h);
  std::vector<std::int64_t> squared;
  EdtScratch scratch;
  for (int c = 0; c < bins; ++c) {
    std::fill(source.begin(), source.end(), std::uint8_t{0});
    bool any = false;
    for (int k = 0; k < span; ++k) {
      const int b = ((c - tolerance_bins + k) % bins + bins) % bins;
      for (const cv::Point& q : by_bin[b]) source[static_cast<std::size_t>(q.y) * w + q.x] = 1;
      any = any || !by_bin[b].empty();
    }
    cv::Mat1f& channel = dt.channels_[c];
    if (!any) {
      channel.setTo(truncation);
      continue;
    }
    // The exact Euclidean transform: the square root (in single precision)
    // of the least squared pixel distance, clamped to the truncation.
    SquaredDistanceTransform(source, w, h, &scratch, &squared);
    for (int y = 0; y < h; ++y) {
      float* row = channel.ptr<float>(y);
      const std::int64_t* sq = squared.data() + static_cast<std::size_t>(y) * w;
      for (int x = 0; x < w; ++x)
        row[x] = sq[x] == kFar ? truncation : std::min(std::sqrt(static_cast<float>(sq[x])), truncation);
    }
  }
  // Every edge pixel is in at least its own bin's channel, so the
  // orientation-free DT is exactly the minimum over the channels.
  cv::Mat1f& combined = dt.channels_[bins];
  dt.channels_[0].copyTo(combined);
  cv::Mat& combined_mat = combined;  // plain Mat: Mat_ arguments would pick std::min
  for (int c = 1; c < bins; ++c) {
    cv::min(combined_mat, static_cast<const cv::Mat&>(dt.channels_[c]), combined_mat);
  }
  assert(dt.channels_[0].data == dt.storage_.data);
  return dt;
}

const cv::Mat1f& OrientedDistanceTransform::Channel(int bin) const {
  if (bin < 0 || bin >= bins_) {
    throw std::out_of_range("OrientedDistanceTransform::Channel: bin " + std::to_string(bin) +
                            " not in [0, " + std::to_string(bins_) + ")");
  }
  return channels_[static_cast<std::size_t>(bin)];
}

const cv::Mat1f& OrientedDistanceTransform::Combined() const {
  if (empty()) throw std::out_of_range("OrientedDistanceTransform::Combined: transform is empty");
  return channels_[static_cast<std::size_t>(bins_)];
}

}  // namespace mvpose::exemplar
