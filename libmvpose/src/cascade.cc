#include "mvpose/cascade.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <tuple>

#include <tbb/parallel_for.h>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/sq/metrics.h"

namespace mvpose {
namespace {

// Closest points of two rays (origin, unit direction); the midpoint, or
// false for (near) parallel rays or a point behind either origin.
bool RayMidpoint(const Eigen::Vector3d& o1, const Eigen::Vector3d& d1, const Eigen::Vector3d& o2,
                 const Eigen::Vector3d& d2, Eigen::Vector3d* mid) {
  const Eigen::Vector3d w = o1 - o2;
  const double b = d1.dot(d2), d = d1.dot(w), e = d2.dot(w);
  const double denom = 1.0 - b * b;
  if (denom < 1e-9) return false;
  const double s = (b * e - d) / denom;
  const double t = (e - b * d) / denom;
  if (s <= 0 || t <= 0) return false;
  *mid = 0.5 * ((o1 + s * d1) + (o2 + t * d2));
  return true;
}

// Visits the pixels of the segment a-b (Bresenham; every pixel of an
// x-major line has one per column, of a y-major line one per row).
template <typename Fn>
void Bresenham(cv::Point a, cv::Point b, const Fn& fn) {
  int dx = std::abs(b.x - a.x), sx = a.x < b.x ? 1 : -1;
  int dy = -std::abs(b.y - a.y), sy = a.y < b.y ? 1 : -1;
  int err = dx + dy;
  for (;;) {
    fn(a.x, a.y);
    if (a.x == b.x && a.y == b.y) break;
    const int e2 = 2 * err;
    if (e2 >= dy) err += dy, a.x += sx;
    if (e2 <= dx) err += dx, a.y += sy;
  }
}

// One search of exemplar verification: the best pixel of the segment a-b
// of view `view` for leaf `leaf`. Ordered so that equal searches are adjacent.
struct SegmentSearch {
  int view = -1;
  std::uint32_t leaf = 0;
  cv::Point a, b;
  bool operator<(const SegmentSearch& o) const {
    return std::tie(view, leaf, a.x, a.y, b.x, b.y) < std::tie(o.view, o.leaf, o.a.x, o.a.y, o.b.x, o.b.y);
  }
};

// Clips the segment p0-p1 to a rectangle (Liang-Barsky); false if outside.
bool ClipSegment(const cv::Rect& r, Eigen::Vector2d* p0, Eigen::Vector2d* p1) {
  double t0 = 0, t1 = 1;
  const Eigen::Vector2d d = *p1 - *p0;
  const double lo[2] = {static_cast<double>(r.x), static_cast<double>(r.y)};
  const double hi[2] = {static_cast<double>(r.x + r.width - 1), static_cast<double>(r.y + r.height - 1)};
  for (int k = 0; k < 2; ++k) {
    const double p[2] = {-d[k], d[k]};
    const double q[2] = {(*p0)[k] - lo[k], hi[k] - (*p0)[k]};
    for (int m = 0; m < 2; ++m) {
      if (p[m] == 0) {
        if (q[m] < 0) return false;
        continue;
      }
      const double t = q[m] / p[m];
      if (p[m] < 0) t0 = std::max(t0, t);
      else t1 = std::min(t1, t);
    }
  }
  if (t0 > t1) return false;
  const Eigen::Vector2d a = *p0 + t0 * d, b = *p0 + t1 * d;
  *p0 = a;
  *p1 = b;
  return true;
}

}  // namespace

Eigen::Vector3d PersonView::RayThrough(double x_scaled, double y_scaled) const {
  return camera->PixelRayDirection(Eigen::Vector2d(x_scaled / scale, y_scaled / scale)).normalized();
}

bool PersonView::ProjectScaled(const Eigen::Vector3d& X, Eigen::Vector2d* pixel) const {
  Eigen::Vector2d p;
  if (!camera->Project(X, &p)) return false;
  *pixel = scale * p;
  return true;
}

void FillLocations(const sq::BodyShape& shape, Hypothesis* hyp) {
  hyp->locations = sq::PoseBody(shape, hyp->pose).locations;
}

void RankAndSuppress(std::vector<Hypothesis>* hyps, double nms_distance, int max_keep) {
  std::stable_sort(hyps->begin(), hyps->end(),
                   [](const Hypothesis& a, const Hypothesis& b) { return a.log_score > b.log_score; });
  if (nms_distance <= 0) {
    if (max_keep > 0 && static_cast<int>(hyps->size()) > max_keep) hyps->resize(static_cast<std::size_t>(max_keep));
    return;
  }
  std::vector<std::array<Eigen::Vector3d, sq::kNumLocations>> loc(hyps->size());
  for (std::size_t i = 0; i < hyps->size(); ++i) loc[i] = (*hyps)[i].locations;
  const std::vector<int> kept = exemplar::SuppressByPoseDistance(loc, nms_distance, max_keep);
  std::vector<Hypothesis> out;
  out.reserve(kept.size());
  for (int i : kept) out.push_back(std::move((*hyps)[i]));
  *hyps = std::move(out);
}

std::vector<Hypothesis> ExemplarHypothesisGenerator::Generate(const PersonFrame& frame) {
  if (!frame.tree || !frame.pose_space || !frame.leaf_dts || !frame.shape)
    throw std::invalid_argument("ExemplarHypothesisGenerator: the frame has no tree, pose space or shape");
  stats_.assign(frame.views.size(), {});
  std::vector<std::vector<exemplar::LeafMatch>> matches(frame.views.size());
  std::vector<exemplar::ViewLeafMatches> by_view(frame.views.size());
  for (std::size_t v = 0; v < frame.views.size(); ++v) {
    const exemplar::ViewFeatures& f = frame.views[v].features;
    matches[v] = exemplar::MatchView(*frame.tree, f, frame.match_likelihoods, options_.match, &stats_[v]);
    by_view[v] = {&f, static_cast<int>(v), &matches[v]};
  }
  const auto embed = [&](const exemplar::PoseCandidate& c) {
    const Eigen::Vector3d ray = frame.views[c.view].RayThrough(c.x, c.y);
    return exemplar::ExemplarPoseToWorld(frame.pose_space->PoseOf(c.key), ray, Eigen::Vector3d::Zero());
  };
  const std::vector<exemplar::PoseCandidate> selected =
      exemplar::SelectFromLeafMatches(*frame.tree, by_view, *frame.leaf_dts, frame.selection_likelihoods,
                                      *frame.shape, embed, options_.selection, &selection_stats_);
  std::vector<Hypothesis> out(selected.size());
  tbb::parallel_for(std::size_t{0}, selected.size(), [&](std::size_t i) {
    const exemplar::PoseCandidate& c = selected[i];
    Hypothesis& h = out[i];
    h.pose = embed(c);
    h.key = c.key;
    h.leaf = c.leaf;
    h.source_view = c.view;
    h.source_pixel = Eigen::Vector2d(c.x, c.y);
    h.log_selection = c.log_posterior;
    h.log_score = c.log_posterior;
  });
  return out;
}

void ExemplarVerifier::Verify(const PersonFrame& frame, std::vector<Hypothesis>* hyps) {
  if (!frame.tree || !frame.pose_space || !frame.leaf_dts || !frame.shape)
    throw std::invalid_argument("ExemplarVerifier: the frame has no tree, pose space or shape");
  const int n_views = static_cast<int>(frame.views.size());
  if (n_views < 2) throw std::invalid_argument("ExemplarVerifier: at least 2 views are needed");
  if (options_.max_input > 0 && static_cast<int>(hyps->size()) > options_.max_input)
    hyps->resize(static_cast<std::size_t>(options_.max_input));
  // Heading of each view's exemplar frame (mvpose.md §3 step 1, open point
  // 4): from the viewing ray to the carved person (its ground point; the
  // heading only depends on the ray's ground projection), which also holds
  // psi_corr; the optical axis only without a blob. With a 22.5-degree (or
  // coarser) psi grid the optical axes snap to the wrong neighbour for
  // subjects 10-20 degrees off-axis.
  std::vector<double> axis_yaw(n_views);
  const bool have_blob = frame.foot_point.allFinite() && frame.foot_point.squaredNorm() > 0;
  for (int v = 0; v < n_views; ++v) {
    const sq::Camera& cam = *frame.views[v].camera;
    axis_yaw[v] = exemplar::ExemplarYaw(have_blob ? Eigen::Vector3d(frame.foot_point - cam.center())
                                                  : cam.OpticalAxis());
  }
  // Pass 1: per hypothesis and other view, the leaf and the pixel segment
  // of the ray to search. Hypotheses can share both (poses of one leaf match
  // that land in the same leaf of another view), so each distinct search is
  // done once (pass 2) and the hypotheses read its result (pass 3).
  const std::size_t n_hyps = hyps->size();
  const std::size_t slots = static_cast<std::size_t>(n_views);
  std::vector<SegmentSearch> searches(n_hyps * slots);  // [hypothesis * n_views + j]; view -1 = none
  std::vector<char> searchable(n_hyps, 0);
  tbb::parallel_for(std::size_t{0}, n_hyps, [&](std::size_t idx) {
    const Hypothesis& h = (*hyps)[idx];
    const int i = h.source_view;
    if (i < 0 || i >= n_views) return;
    const PersonView& vi = frame.views[i];
    const Eigen::Vector3d ci = vi.camera->center();
    const Eigen::Vector3d di = vi.RayThrough(h.source_pixel.x(), h.source_pixel.y());
    // Depth interval: within [min_depth, max_depth] and the torso-height band.
    double lo = options_.min_depth, hi = options_.max_depth;
    if (std::abs(di.z()) > 1e-9) {
      double a = (options_.min_torso_height - ci.z()) / di.z();
      double b = (options_.max_torso_height - ci.z()) / di.z();
      if (a > b) std::swap(a, b);
      lo = std::max(lo, a);
      hi = std::min(hi, b);
    } else if (ci.z() < options_.min_torso_height || ci.z() > options_.max_torso_height) {
      return;
    }
    if (have_blob && options_.blob_radius > 0) {
      // |(ci + l di - foot)_xy| <= r: a quadratic in l.
      const Eigen::Vector2d q0 = (ci - frame.foot_point).head<2>(), dq = di.head<2>();
      const double A = dq.squaredNorm(), B = 2 * q0.dot(dq),
                   C = q0.squaredNorm() - options_.blob_radius * options_.blob_radius;
      if (A > 1e-12) {
        const double disc = B * B - 4 * A * C;
        if (disc < 0) return;
        const double sq = std::sqrt(disc);
        lo = std::max(lo, (-B - sq) / (2 * A));
        hi = std::min(hi, (-B + sq) / (2 * A));
      } else if (C > 0) {
        return;
      }
    }
    if (!(lo < hi)) return;
    for (int j = 0; j < n_views; ++j) {
      if (j == i) continue;
      const PersonView& vj = frame.views[j];
      const std::uint64_t key_j = frame.pose_space->ShiftHeading(h.key, axis_yaw[i] - axis_yaw[j]);
      const auto leaf_j = frame.tree->FindLeaf(key_j);
      if (!leaf_j) return;
      // The visible part of the ray in view j, as a pixel segment.
      Eigen::Vector2d a, b;
      double l0 = lo, l1 = hi;
      const double depth_min = 0.05;
      auto depth_at = [&](double l) { return vj.camera->Depth(ci + l * di); };
      if (depth_at(l0) < depth_min && depth_at(l1) < depth_min) return;
      if (depth_at(l0) < depth_min || depth_at(l1) < depth_min) {
        // Bisect to the depth_min crossing.
        double good = depth_at(l0) >= depth_min ? l0 : l1, bad = depth_at(l0) >= depth_min ? l1 : l0;
        for (int it = 0; it < 50; ++it) {
          const double m = 0.5 * (good + bad);
          (depth_at(m) >= depth_min ? good : bad) = m;
        }
        (depth_at(l0) >= depth_min ? l1 : l0) = good;
      }
      if (!vj.ProjectScaled(ci + l0 * di, &a) || !vj.ProjectScaled(ci + l1 * di, &b)) return;
      if (!ClipSegment(vj.features.edges.roi, &a, &b)) return;
      searches[idx * slots + j] = {j, *leaf_j,
                                   cv::Point(static_cast<int>(std::lround(a.x())), static_cast<int>(std::lround(a.y()))),
                                   cv::Point(static_cast<int>(std::lround(b.x())), static_cast<int>(std::lround(b.y())))};
    }
    searchable[idx] = 1;
  });
  // The distinct searches; search_of[slot] indexes them.
  std::vector<std::size_t> order;
  for (std::size_t idx = 0; idx < n_hyps; ++idx)
    if (searchable[idx])
      for (std::size_t j = 0; j < slots; ++j)
        if (searches[idx * slots + j].view >= 0) order.push_back(idx * slots + j);
  std::sort(order.begin(), order.end(),
            [&](std::size_t a, std::size_t b) { return searches[a] < searches[b] || (!(searches[b] < searches[a]) && a < b); });
  std::vector<std::size_t> search_of(searches.size(), 0);
  std::vector<SegmentSearch> distinct;
  for (std::size_t k = 0; k < order.size(); ++k) {
    if (k == 0 || searches[order[k - 1]] < searches[order[k]]) distinct.push_back(searches[order[k]]);
    search_of[order[k]] = distinct.size() - 1;
  }
  search_stats_.searches = static_cast<std::int64_t>(order.size());
  search_stats_.distinct = static_cast<std::int64_t>(distinct.size());
  // Pass 2: the best pixel of each distinct segment by (E8) of d_bi, the
  // first one along it on ties. Pixels are scored in the order of an upper
  // bound from the forward term alone (LeafPoseLogPosteriorBound) and the
  // full d_bi stops once no bound can reach the best: the same pixel as
  // scoring them all, at a fraction of the cost.
  // The forward terms through one ChamferTable per view holding the leaves
  // that view searches (set index per leaf in table_set).
  std::vector<std::unique_ptr<exemplar::ChamferTable>> tables(slots);
  std::vector<std::vector<std::int32_t>> table_set(slots);
  {
    const cv::Rect bounds = exemplar::PointBounds(frame.tree->all_points());
    for (const SegmentSearch& task : distinct) {
      const std::size_t j = static_cast<std::size_t>(task.view);
      if (!tables[j]) {
        tables[j] = std::make_unique<exemplar::ChamferTable>(frame.views[j].features.dt, bounds);
        table_set[j].assign(frame.tree->nodes().size(), -1);
      }
      std::int32_t& set = table_set[j][task.leaf];
      if (set < 0)
        set = static_cast<std::int32_t>(tables[j]->Add(frame.tree->points(frame.tree->nodes()[task.leaf]), 1));
    }
  }
  std::atomic<std::int64_t> pixels_walked{0}, pixels_scored{0};
  std::vector<double> best_of(distinct.size(), -std::numeric_limits<double>::infinity());
  std::vector<cv::Point> best_q_of(distinct.size());
  tbb::parallel_for(std::size_t{0}, distinct.size(), [&](std::size_t k) {
    const SegmentSearch& task = distinct[k];
    const PersonView& vj = frame.views[task.view];
    const exemplar::ChamferTable& table = *tables[static_cast<std::size_t>(task.view)];
    const auto table_index = static_cast<std::uint32_t>(table_set[static_cast<std::size_t>(task.view)][task.leaf]);
    const std::shared_ptr<const exemplar::OrientedDistanceTransform> leaf_dt_held = frame.leaf_dts->Get(task.leaf);
    const exemplar::OrientedDistanceTransform& leaf_dt = *leaf_dt_held;
    struct Pixel {
      cv::Point q;
      float forward;
      double bound;
      int along;
    };
    std::vector<Pixel> pixels;
    Bresenham(task.a, task.b, [&](int x, int y) {
      if (!vj.features.LocationAllowed(x, y)) return;
      const float forward = table.Uni(table_index, x, y);
      pixels.push_back({cv::Point(x, y), forward,
                        exemplar::LeafPoseLogPosteriorBound(*frame.tree, task.leaf, forward,
                                                            frame.selection_likelihoods),
                        static_cast<int>(pixels.size())});
    });
    std::sort(pixels.begin(), pixels.end(), [](const Pixel& p, const Pixel& q) {
      return p.bound > q.bound || (p.bound == q.bound && p.along < q.along);
    });
    double best = -std::numeric_limits<double>::infinity();
    cv::Point best_q;
    int best_along = 0;
    std::int64_t scored = 0;
    for (const Pixel& p : pixels) {
      if (p.bound < best) break;
      ++scored;
      const float o =
          exemplar::ChamferBi(p.forward, leaf_dt, p.q.x, p.q.y, vj.features.edges, options_.crop_pixels).total();
      const double lp = exemplar::LeafPoseLogPosterior(*frame.tree, task.leaf, o, frame.selection_likelihoods);
      if (lp > best || (lp == best && p.along < best_along)) best = lp, best_q = p.q, best_along = p.along;
    }
    best_of[k] = best;
    best_q_of[k] = best_q;
    pixels_walked.fetch_add(static_cast<std::int64_t>(pixels.size()), std::memory_order_relaxed);
    pixels_scored.fetch_add(scored, std::memory_order_relaxed);
  });
  search_stats_.pixels = pixels_walked.load();
  search_stats_.scored = pixels_scored.load();
  // Pass 3: (M1), triangulation and the checks per hypothesis.
  std::vector<char> keep(n_hyps, 0);
  tbb::parallel_for(std::size_t{0}, n_hyps, [&](std::size_t idx) {
    if (!searchable[idx]) return;
    Hypothesis& h = (*hyps)[idx];
    const int i = h.source_view;
    const PersonView& vi = frame.views[i];
    const Eigen::Vector3d ci = vi.camera->center();
    const Eigen::Vector3d di = vi.RayThrough(h.source_pixel.x(), h.source_pixel.y());
    double log_m1 = h.log_selection;  // the source view's own term
    std::vector<Eigen::Vector3d> origins{ci}, directions{di};
    for (int j = 0; j < n_views; ++j) {
      if (j == i) continue;
      const std::size_t k = search_of[idx * slots + j];
      if (!std::isfinite(best_of[k])) return;
      log_m1 += best_of[k];  // (M1)
      const PersonView& vj = frame.views[j];
      origins.push_back(vj.camera->center());
      directions.push_back(vj.RayThrough(best_q_of[k].x, best_q_of[k].y));
    }
    // Pairwise triangulation and the consistency check.
    std::vector<Eigen::Vector3d> points;
    for (std::size_t p = 0; p < origins.size(); ++p)
      for (std::size_t q = p + 1; q < origins.size(); ++q) {
        Eigen::Vector3d m;
        if (!RayMidpoint(origins[p], directions[p], origins[q], directions[q], &m)) return;
        points.push_back(m);
      }
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    for (const auto& p : points) x += p;
    x /= static_cast<double>(points.size());
    for (std::size_t p = 0; p < points.size(); ++p)
      for (std::size_t q = p + 1; q < points.size(); ++q)
        if ((points[p] - points[q]).norm() > options_.consistency_distance) return;
    if (x.z() < options_.min_torso_height || x.z() > options_.max_torso_height) return;
    if (have_blob && options_.blob_radius > 0 &&
        (x - frame.foot_point).head<2>().norm() > options_.blob_radius)
      return;
    // World embedding with the ray to the triangulated point (psi_corr).
    h.pose = exemplar::ExemplarPoseToWorld(frame.pose_space->PoseOf(h.key), (x - ci).normalized(), x);
    h.log_exemplar = log_m1;
    h.log_score = log_m1;
    FillLocations(*frame.shape, &h);
    keep[idx] = 1;
  });
  std::vector<Hypothesis> out;
  for (std::size_t k = 0; k < hyps->size(); ++k)
    if (keep[k]) out.push_back(std::move((*hyps)[k]));
  *hyps = std::move(out);
  RankAndSuppress(hyps, options_.nms_distance, options_.max_keep);
}

}  // namespace mvpose
