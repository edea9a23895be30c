// Oriented chamfer distances between edge-point sets and distance transforms,
// method/exemplar.md §4 (E2), (E3).
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "mvpose/exemplar/edge_point.h"
#include "mvpose/exemplar/features.h"

namespace mvpose::exemplar {

// (E2) d_uni: mean over points[0], points[stride], points[2*stride], ... of
// dt.At(loc_x + p.x, loc_y + p.y, p.bin). Points that land outside dt.roi()
// contribute dt.truncation(). Empty points -> dt.truncation(). Throws
// std::invalid_argument for stride < 1, an empty dt or a point bin >= dt.bins().
float ChamferUni(std::span<const EdgePoint> points, int stride, int loc_x, int loc_y,
                 const OrientedDistanceTransform& dt);

// How ChamferBi computes its reverse term: a scalar loop over the scene
// points of each row, or 16 points at a time with AVX-512 (F and BW, where
// the CPU has them; the DT values by gathers). Both give the same score to the bit: DT values are 0,
// Euclidean pixel distances (>= 1) or the truncation, so their double sums
// are exact in any order. BestGatherKernel(): AVX-512 where available,
// unless the environment variable MVPOSE_GATHER=scalar asks for the loop.
enum class GatherKernel { kScalar, kAvx512 };
bool GatherKernelAvailable(GatherKernel kernel);
GatherKernel BestGatherKernel();
const char* GatherKernelName(GatherKernel kernel);

// Bounding box of the points (empty for no points).
cv::Rect PointBounds(std::span<const EdgePoint> points);

// (E2) d_uni of many fixed point sets (the nodes of an exemplar tree) against
// one DT at many locations. The table holds a copy of the DT's orientation
// channels padded with the truncation by `point_bounds` (the box, relative to
// the location, that the sets' points lie in), and the linear offsets of every
// set's points into that copy. At a location where the set's bounding box
// lies inside the padded copy (every location inside dt.roi() when the points
// lie inside point_bounds) d_uni is a sum over those offsets with no bounds
// test, elsewhere ChamferUni. Uni() equals ChamferUni(points, stride, loc_x,
// loc_y, dt) bit for bit (the sums are exact, see GatherKernel). The points
// must outlive the table; Uni() may be called concurrently.
class ChamferTable {
 public:
  // An empty point_bounds = no padding. Throws std::invalid_argument for an
  // empty dt or a padded copy of more than 2^31 values.
  explicit ChamferTable(const OrientedDistanceTransform& dt, const cv::Rect& point_bounds = {});

  // Adds points[0], points[stride], ... as the next set and returns its
  // index (0, 1, ...). Throws std::invalid_argument for stride < 1 or a
  // point bin >= dt.bins().
  std::uint32_t Add(std::span<const EdgePoint> points, int stride);
  void Reserve(std::size_t sets, std::size_t points);

  float Uni(std::uint32_t set, int loc_x, int loc_y) const;

  std::size_t size() const { return sets_.size(); }
  const OrientedDistanceTransform& dt() const { return *dt_; }
  // Bytes held (the padded copy and the offsets).
  std::size_t bytes() const;

 private:
  struct Set {
    std::span<const EdgePoint> points;
    int stride = 1;
    std::uint32_t begin = 0, count = 0;  // into offsets_
    int x0 = 0, y0 = 0, x1 = -1, y1 = -1;  // bounding box of the used points (inclusive)
  };
  const OrientedDistanceTransform* dt_;
  int pad_left_ = 0, pad_top_ = 0, width_ = 0, height_ = 0;  // of the padded copy
  std::vector<float> padded_;  // bins channels of height_ rows of width_ values
  std::vector<Set> sets_;
  std::vector<std::int32_t> offsets_;
};

// An exemplar's own DT: roi = bounding box of the points (exemplar coordinates)
// grown by `margin` px on every side. Use margin >= the reverse-term crop of
// ChamferBi so that every scene point in the crop lies inside the roi. Throws
// std::invalid_argument for empty points, margin < 0, or bad DT arguments.
OrientedDistanceTransform ExemplarDistanceTransform(std::span<const EdgePoint> points,
                                                    int orientation_bins,
                                                    int orientation_tolerance_bins,
                                                    float truncation, int margin);

struct BiChamferScore {
  float forward = 0;       // d_uni(exemplar at loc, scene)
  float reverse = 0;       // d_uni(cropped scene edges, exemplar)
  int reverse_points = 0;  // scene edge points inside the crop
  float total() const { return forward + reverse; }  // (E3)
};

// (E3) with the 10-px crop of method/exemplar.md §4, read as: scene edge points
// q with exemplar_dt.AtAny(q - loc) <= crop_px enter the reverse term, each
// looked up as exemplar_dt.At(q.x - loc_x, q.y - loc_y, q.bin). Only scene
// points inside the exemplar DT's roi (shifted to loc) are visited, through
// EdgeMap::row_begin. If no scene point is in the crop, reverse = 0 and
// reverse_points = 0: the score is then the forward term alone, which is large
// anyway when the exemplar sits on no scene edges.
// Throws std::invalid_argument if the DTs or the scene disagree on the number
// of bins, a DT is empty, the scene's row_begin does not match its roi, or
// crop_px is not in [0, exemplar_dt.truncation()) (at or above the truncation
// the crop would not be a distance band).
BiChamferScore ChamferBi(std::span<const EdgePoint> exemplar,
                         const OrientedDistanceTransform& exemplar_dt, int loc_x, int loc_y,
                         const EdgeMap& scene, const OrientedDistanceTransform& scene_dt,
                         float crop_px = 10.f);
// The same with the forward term already computed (ChamferUni(exemplar, 1,
// loc_x, loc_y, scene_dt), e.g. as the bound of a lazy ranking): only the
// reverse term is computed; the total is bit-identical.
BiChamferScore ChamferBi(float forward, const OrientedDistanceTransform& exemplar_dt, int loc_x, int loc_y,
                         const EdgeMap& scene, float crop_px = 10.f, GatherKernel kernel = BestGatherKernel());

// ChamferBi(exemplar, ExemplarDistanceTransform(exemplar, scene.orientation_bins,
// orientation_tolerance_bins, truncation, margin), loc_x, loc_y, scene,
// scene_dt, crop_px) without building the exemplar's DT: each scene point in
// the DT's roi gets its distances to the nearest exemplar points directly
// (the square root of the least squared pixel distance, as the exact
// transform computes it). The same score to the bit; faster for a point set
// scored once against a scene with few edge points in its roi (a rendered
// outline: a few hundred points each), slower than a DT reused many times.
// Throws as ChamferBi and ExemplarDistanceTransform do.
BiChamferScore ChamferBiDirect(std::span<const EdgePoint> exemplar, int loc_x, int loc_y, const EdgeMap& scene,
                               const OrientedDistanceTransform& scene_dt, int orientation_tolerance_bins,
                               float truncation, int margin, float crop_px = 10.f);

// Symmetric exemplar-to-exemplar distance for clustering, both at their origins:
// ChamferUni(a, 1, 0, 0, dt_b) + ChamferUni(b, 1, 0, 0, dt_a).
// Throws std::invalid_argument if dt_a and dt_b have different bins.
float ChamferBetween(std::span<const EdgePoint> a, const OrientedDistanceTransform& dt_a,
                     std::span<const EdgePoint> b, const OrientedDistanceTransform& dt_b);

}  // namespace mvpose::exemplar
