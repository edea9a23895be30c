// Oriented chamfer distances between edge-point sets and distance transforms,
// method/exemplar.md §4 (E2), (E3).
#pragma once

#include <span>

#include "mvpose/exemplar/edge_point.h"
#include "mvpose/exemplar/features.h"

namespace mvpose::exemplar {

// (E2) d_uni: mean over points[0], points[stride], points[2*stride], ... of
// dt.At(loc_x + p.x, loc_y + p.y, p.bin). Points that land outside dt.roi()
// contribute dt.truncation(). Empty points -> dt.truncation(). Throws
// std::invalid_argument for stride < 1, an empty dt or a point bin >= dt.bins().
float ChamferUni(std::span<const EdgePoint> points, int stride, int loc_x, int loc_y,
                 const OrientedDistanceTransform& dt);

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
                         const EdgeMap& scene, float crop_px = 10.f);

// Symmetric exemplar-to-exemplar distance for clustering, both at their origins:
// ChamferUni(a, 1, 0, 0, dt_b) + ChamferUni(b, 1, 0, 0, dt_a).
// Throws std::invalid_argument if dt_a and dt_b have different bins.
float ChamferBetween(std::span<const EdgePoint> a, const OrientedDistanceTransform& dt_a,
                     std::span<const EdgePoint> b, const OrientedDistanceTransform& dt_b);

}  // namespace mvpose::exemplar
