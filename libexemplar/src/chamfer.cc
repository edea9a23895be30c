// Oriented chamfer distances, method/exemplar.md §4 (E2), (E3).
#include "mvpose/exemplar/chamfer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace mvpose::exemplar {
namespace {

void CheckDt(const OrientedDistanceTransform& dt, const char* what) {
  if (dt.empty()) throw std::invalid_argument(std::string(what) + " is empty");
}

}  // namespace

float ChamferUni(std::span<const EdgePoint> points, int stride, int loc_x, int loc_y,
                 const OrientedDistanceTransform& dt) {
  if (stride < 1) throw std::invalid_argument("ChamferUni: stride must be >= 1");
  CheckDt(dt, "ChamferUni: dt");
  if (points.empty()) return dt.truncation();
  const int last_bin = dt.bins() - 1;
  bool bad_bin = false;
  // The bin check is folded into a flag so that the loop body stays branch-free
  // apart from the roi test; four accumulators break the dependency chain of
  // the sum (the loop is bound by add latency otherwise).
  auto lookup = [&](const EdgePoint& p) {
    bad_bin |= p.bin > last_bin;
    return static_cast<double>(dt.At(loc_x + p.x, loc_y + p.y, std::min<int>(p.bin, last_bin)));
  };
  const std::size_t n = points.size();
  const std::size_t step = static_cast<std::size_t>(stride);
  double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
  std::size_t i = 0;
  for (; i + 3 * step < n; i += 4 * step) {
    s0 += lookup(points[i]);
    s1 += lookup(points[i + step]);
    s2 += lookup(points[i + 2 * step]);
    s3 += lookup(points[i + 3 * step]);
  }
  for (; i < n; i += step) s0 += lookup(points[i]);
  const std::size_t count = (n - 1) / step + 1;
  if (bad_bin) {
    throw std::invalid_argument("ChamferUni: points has a bin >= dt.bins() (" +
                                std::to_string(dt.bins()) + ")");
  }
  return static_cast<float>(((s0 + s1) + (s2 + s3)) / static_cast<double>(count));
}

OrientedDistanceTransform ExemplarDistanceTransform(std::span<const EdgePoint> points,
                                                    int orientation_bins,
                                                    int orientation_tolerance_bins,
                                                    float truncation, int margin) {
  if (points.empty()) throw std::invalid_argument("ExemplarDistanceTransform: points is empty");
  if (margin < 0) throw std::invalid_argument("ExemplarDistanceTransform: margin must be >= 0");
  int min_x = std::numeric_limits<int>::max(), min_y = min_x;
  int max_x = std::numeric_limits<int>::min(), max_y = max_x;
  for (const EdgePoint& p : points) {
    min_x = std::min<int>(min_x, p.x);
    max_x = std::max<int>(max_x, p.x);
    min_y = std::min<int>(min_y, p.y);
    max_y = std::max<int>(max_y, p.y);
  }
  const cv::Rect roi(min_x - margin, min_y - margin, max_x - min_x + 1 + 2 * margin,
                     max_y - min_y + 1 + 2 * margin);
  return OrientedDistanceTransform::ComputeFromPoints(points, roi, orientation_bins,
                                                      orientation_tolerance_bins, truncation);
}

BiChamferScore ChamferBi(std::span<const EdgePoint> exemplar,
                         const OrientedDistanceTransform& exemplar_dt, int loc_x, int loc_y,
                         const EdgeMap& scene, const OrientedDistanceTransform& scene_dt,
                         float crop_px) {
  CheckDt(exemplar_dt, "ChamferBi: exemplar_dt");
  CheckDt(scene_dt, "ChamferBi: scene_dt");
  if (exemplar_dt.bins() != scene_dt.bins() || scene.orientation_bins != scene_dt.bins()) {
    throw std::invalid_argument("ChamferBi: exemplar_dt, scene and scene_dt must have the same bins");
  }
  return ChamferBi(ChamferUni(exemplar, 1, loc_x, loc_y, scene_dt), exemplar_dt, loc_x, loc_y, scene, crop_px);
}

BiChamferScore ChamferBi(float forward, const OrientedDistanceTransform& exemplar_dt, int loc_x, int loc_y,
                         const EdgeMap& scene, float crop_px) {
  CheckDt(exemplar_dt, "ChamferBi: exemplar_dt");
  if (exemplar_dt.bins() != scene.orientation_bins) {
    throw std::invalid_argument("ChamferBi: exemplar_dt and scene must have the same bins");
  }
  if (!(crop_px >= 0) || !(crop_px < exemplar_dt.truncation())) {
    throw std::invalid_argument("ChamferBi: crop_px must be in [0, exemplar_dt.truncation())");
  }
  if (scene.row_begin.size() != static_cast<std::size_t>(scene.roi.height) + 1 ||
      scene.row_begin.back() != static_cast<int>(scene.points.size()) ||
      scene.row_begin.front() != 0) {
    throw std::invalid_argument("ChamferBi: scene.row_begin does not match scene.roi and scene.points");
  }

  BiChamferScore score;
  score.forward = forward;

  // Reverse term: scene points inside the exemplar DT's roi placed at loc.
  const cv::Rect& er = exemplar_dt.roi();
  const int x_begin = er.x + loc_x;
  const int x_end = x_begin + er.width;
  const int y_begin = std::max(er.y + loc_y, scene.roi.y);
  const int y_end = std::min(er.y + loc_y + er.height, scene.roi.y + scene.roi.height);
  const int last_bin = exemplar_dt.bins() - 1;
  double sum = 0;
  int count = 0;
  bool bad_bin = false;
  for (int y = y_begin; y < y_end; ++y) {
    const int r = y - scene.roi.y;
    const int b = scene.row_begin[r];
    const int e = scene.row_begin[r + 1];
    if (b > e) throw std::invalid_argument("ChamferBi: scene.row_begin is not monotonic");
    const EdgePoint* row = scene.points.data();
    // Points of a row are sorted by x.
    const EdgePoint* it = std::lower_bound(row + b, row + e, x_begin,
                                           [](const EdgePoint& p, int x) { return p.x < x; });
    for (; it != row + e && it->x < x_end; ++it) {
      const int ex = it->x - loc_x;
      const int ey = y - loc_y;
      if (exemplar_dt.AtAny(ex, ey) > crop_px) continue;
      bad_bin |= it->bin > last_bin;
      sum += exemplar_dt.At(ex, ey, std::min<int>(it->bin, last_bin));
      ++count;
    }
  }
  if (bad_bin) throw std::invalid_argument("ChamferBi: scene.points has a bin >= bins");
  score.reverse_points = count;
  score.reverse = count > 0 ? static_cast<float>(sum / count) : 0.f;
  return score;
}

float ChamferBetween(std::span<const EdgePoint> a, const OrientedDistanceTransform& dt_a,
                     std::span<const EdgePoint> b, const OrientedDistanceTransform& dt_b) {
  CheckDt(dt_a, "ChamferBetween: dt_a");
  CheckDt(dt_b, "ChamferBetween: dt_b");
  if (dt_a.bins() != dt_b.bins()) {
    throw std::invalid_argument("ChamferBetween: dt_a and dt_b must have the same bins");
  }
  return ChamferUni(a, 1, 0, 0, dt_b) + ChamferUni(b, 1, 0, 0, dt_a);
}

}  // namespace mvpose::exemplar
