// Oriented edge features of an image region and their multi-feature
// (one channel per orientation bin) truncated distance transforms.
//
// method/mvpose.md §1 items 7-8: Canny edges kept where the 3x3-dilated
// foreground mask is set; method/exemplar.md §4 (E1): one Euclidean distance
// transform per orientation bin. Orientation is that of the edge normal (the
// intensity-gradient direction) modulo pi, see edge_point.h.
#pragma once

#include <cassert>
#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mvpose/exemplar/edge_point.h"

namespace mvpose::exemplar {

// Largest number of orientation bins: bin values must stay below kNoEdge.
inline constexpr int kMaxOrientationBins = kNoEdge;

struct FeatureOptions {
  int orientation_bins = kDefaultOrientationBins;  // over [0, pi), 1..kMaxOrientationBins
  // Each edge pixel also enters the DT channels of its +-orientation_tolerance_bins
  // neighbouring bins (cyclic), so that orientation noise across a bin border does
  // not break a match; 0 = strict (E1).
  int orientation_tolerance_bins = 1;
  // Gaussian pre-blur of the grey image before Canny/Sobel; 0 = none.
  double blur_sigma = 1.0;
  // Canny hysteresis thresholds on the L2 magnitude of the 3x3 Sobel gradient
  // of the blurred 8-bit grey image. A step of height h blurred with sigma 1
  // peaks at about 2.7 h, so 90 starts an edge at a contrast of about 33 grey
  // levels and 30 continues it down to about 11: silhouettes of people against
  // typical backgrounds pass, sensor noise and weak texture do not.
  double canny_low = 30, canny_high = 90;
  // Side of the square structuring element that dilates the foreground mask:
  // 0 = no dilation, otherwise odd (method/mvpose.md: 3x3).
  int mask_dilation = 3;
  float dt_truncation = 30.f;  // DT values are min(distance, truncation), pixels; > 0

  // True if every field is in range; otherwise false and, if `why` is given,
  // a message naming the first offending field.
  bool IsValid(std::string* why = nullptr) const;
};

// Bin of an edge-normal (gradient) direction: floor(wrap(angle, [0, pi)) / (pi / bins)),
// in [0, bins). The angle is in radians, any finite value; angles that are
// multiples of pi map to bin 0. Throws std::invalid_argument for a
// non-finite angle or bins outside [1, kMaxOrientationBins].
int OrientationBin(double gradient_angle, int bins);

struct EdgeMap {
  cv::Rect roi;                      // image coordinates covered
  int orientation_bins = kDefaultOrientationBins;
  cv::Mat1b bins;                    // roi.size(); bin of the edge pixel or kNoEdge
  std::vector<EdgePoint> points;     // edge pixels in image coordinates, row-major order
  std::vector<int> row_begin;        // size roi.height + 1: points of image row roi.y + r are [row_begin[r], row_begin[r+1])

  bool empty() const { return points.empty(); }
};

// Canny edges of `image` (8UC1 or 8UC3 BGR, covering exactly `roi`: pixel (0,0)
// of the Mat is image coordinate roi.tl()) kept only where the dilated
// `foreground` (8UC1, same size as image; empty Mat = everywhere) is non-zero;
// orientation = Sobel gradient direction of the blurred grey image. Throws
// std::invalid_argument on size/type mismatch or invalid options (message names
// the argument). `roi` must lie within the int16 range of EdgePoint.
EdgeMap ExtractEdges(const cv::Mat& image, const cv::Mat& foreground, const cv::Rect& roi,
                     const FeatureOptions& options);

// An EdgeMap holding given points (points outside roi or with bin >=
// orientation_bins are an error); used for exemplars and tests. The points are
// stably sorted into row-major order; if several points share a pixel, all are
// kept in `points` (and all enter a distance transform) and `bins` holds the
// first one's bin.
EdgeMap EdgeMapFromPoints(const std::vector<EdgePoint>& points, const cv::Rect& roi, int orientation_bins);

// (E1): one truncated Euclidean DT channel per orientation bin, plus the
// orientation-free DT (to edges of any bin), over edges.roi. Distances are
// exact (Euclidean to the nearest edge pixel centre of the channel's bins
// inside the roi), then clamped to the truncation. A default-constructed
// object is empty. Copies share the (immutable) data.
class OrientedDistanceTransform {
 public:
  OrientedDistanceTransform() = default;

  // Channel b holds the distance to edge pixels whose bin is within
  // +-orientation_tolerance_bins of b (cyclic). Throws std::invalid_argument
  // for an empty roi, bad bins, points outside the roi, a negative tolerance or
  // a truncation that is not positive and finite.
  static OrientedDistanceTransform Compute(const EdgeMap& edges, int orientation_tolerance_bins,
                                           float truncation);
  // The same from a point list (any order) over `roi`, e.g. exemplar points.
  static OrientedDistanceTransform ComputeFromPoints(std::span<const EdgePoint> points,
                                                     const cv::Rect& roi, int orientation_bins,
                                                     int orientation_tolerance_bins,
                                                     float truncation);

  const cv::Rect& roi() const { return roi_; }
  int bins() const { return bins_; }
  float truncation() const { return truncation_; }
  int tolerance_bins() const { return tolerance_bins_; }
  bool empty() const { return storage_.empty(); }

  // Value at image pixel (x, y) in channel `bin` (0 <= bin < bins(), checked
  // by assert only); `truncation` outside roi.
  float At(int x, int y, int bin) const {
    assert(bin >= 0 && bin < bins_);
    return Lookup(x, y, bin);
  }
  // Orientation-free DT.
  float AtAny(int x, int y) const { return Lookup(x, y, bins_); }

  // DT image of channel `bin` over roi (throws std::out_of_range for a bad bin).
  const cv::Mat1f& Channel(int bin) const;
  // Orientation-free DT image over roi.
  const cv::Mat1f& Combined() const;
  // The values of all channels, for vectorised look-ups: (x, y, bin) inside
  // roi is Data()[(bin * roi.height + y - roi.y) * roi.width + x - roi.x]
  // (bin = bins() is the orientation-free channel). Null when empty.
  const float* Data() const { return empty() ? nullptr : reinterpret_cast<const float*>(storage_.data); }

 private:
  float Lookup(int x, int y, int channel) const {
    // Unsigned comparison folds the four range tests into two.
    const unsigned cx = static_cast<unsigned>(x - roi_.x);
    const unsigned cy = static_cast<unsigned>(y - roi_.y);
    if (cx >= static_cast<unsigned>(roi_.width) || cy >= static_cast<unsigned>(roi_.height)) {
      return truncation_;
    }
    const float* data = reinterpret_cast<const float*>(storage_.data);
    return data[(static_cast<std::size_t>(channel) * static_cast<unsigned>(roi_.height) + cy) *
                    static_cast<unsigned>(roi_.width) +
                cx];
  }

  cv::Rect roi_;
  int bins_ = 0;
  int tolerance_bins_ = 0;
  float truncation_ = 0.f;
  // (bins + 1) * roi.height rows of roi.width floats, channel after channel;
  // the last channel is the orientation-free DT.
  cv::Mat1f storage_;
  std::vector<cv::Mat1f> channels_;  // row ranges of storage_
};

}  // namespace mvpose::exemplar
