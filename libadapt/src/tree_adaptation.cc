#include "mvpose/adapt/tree_adaptation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <unordered_set>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>

#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/features.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_builder.h"

namespace mvpose::adapt {

using exemplar::EdgePoint;
using exemplar::ExemplarTree;
using exemplar::TreeData;
using exemplar::TreeNode;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double MeanPairDistance(const std::vector<Eigen::Vector2d>& p) {
  double sum = 0;
  std::int64_t n = 0;
  for (std::size_t i = 0; i < p.size(); ++i)
    for (std::size_t j = i + 1; j < p.size(); ++j, ++n) sum += (p[i] - p[j]).norm();
  return n > 0 ? sum / static_cast<double>(n) : 0.0;
}

// U(r) = r^2 log r^2 (C3), from the squared distance.
double Kernel(double r2) { return r2 > 0 ? r2 * std::log(r2) : 0.0; }

// The descendants of a node (all levels below it), depth first.
void Descendants(const ExemplarTree& tree, const TreeNode& n, std::vector<std::uint32_t>* out) {
  for (const TreeNode& c : tree.children(n)) {
    out->push_back(tree.index_of(c));
    Descendants(tree, c, out);
  }
}

}  // namespace

bool ShapeContextOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (points < 3) return fail("points must be >= 3");
  if (radial_bins < 1 || angular_bins < 1) return fail("radial_bins and angular_bins must be >= 1");
  if (!(inner_radius > 0 && outer_radius > inner_radius)) return fail("need 0 < inner_radius < outer_radius");
  if (!(lambda0 >= 0 && std::isfinite(lambda0))) return fail("lambda0 must be finite and >= 0");
  if (!(dummy_cost >= 0 && std::isfinite(dummy_cost))) return fail("dummy_cost must be finite and >= 0");
  return true;
}

std::vector<Eigen::Vector2d> SampleOutline(std::span<const EdgePoint> points, int count) {
  std::vector<Eigen::Vector2d> out;
  const auto n = static_cast<std::int64_t>(points.size());
  if (n == 0 || count <= 0) return out;
  const std::int64_t m = std::min<std::int64_t>(n, count);
  out.reserve(static_cast<std::size_t>(m));
  for (std::int64_t i = 0; i < m; ++i) {
    const EdgePoint& p = points[static_cast<std::size_t>((i * n) / m)];
    out.emplace_back(p.x, p.y);
  }
  return out;
}

Eigen::MatrixXd ShapeContexts(const std::vector<Eigen::Vector2d>& samples, const ShapeContextOptions& o) {
  const int n = static_cast<int>(samples.size());
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(n, o.radial_bins * o.angular_bins);
  const double alpha = MeanPairDistance(samples);
  if (!(alpha > 0)) return h;
  const double log_in = std::log(o.inner_radius), log_out = std::log(o.outer_radius);
  for (int i = 0; i < n; ++i) {
    double total = 0;
    for (int j = 0; j < n; ++j) {
      if (i == j) continue;
      const Eigen::Vector2d d = samples[j] - samples[i];
      const double r = d.norm() / alpha;
      if (!(r > 0)) continue;
      const double lr = std::log(r);
      if (lr < log_in || lr >= log_out) continue;
      const int rb = std::min(o.radial_bins - 1,
                              static_cast<int>((lr - log_in) / (log_out - log_in) * o.radial_bins));
      double theta = std::atan2(d.y(), d.x());
      if (theta < 0) theta += 2 * std::numbers::pi;
      const int tb = std::min(o.angular_bins - 1, static_cast<int>(theta / (2 * std::numbers::pi) * o.angular_bins));
      h(i, rb * o.angular_bins + tb) += 1.0;
      total += 1.0;
    }
    if (total > 0) h.row(i) /= total;
  }
  return h;
}

Eigen::MatrixXd ChiSquaredCosts(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  if (a.cols() != b.cols()) throw std::invalid_argument("ChiSquaredCosts: histograms of different sizes");
  Eigen::MatrixXd c(a.rows(), b.rows());
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    for (Eigen::Index j = 0; j < b.rows(); ++j) {
      double s = 0;
      for (Eigen::Index k = 0; k < a.cols(); ++k) {
        const double sum = a(i, k) + b(j, k);
        if (sum > 0) s += (a(i, k) - b(j, k)) * (a(i, k) - b(j, k)) / sum;
      }
      c(i, j) = 0.5 * s;
    }
  return c;
}

std::vector<int> OptimalAssignment(const Eigen::MatrixXd& cost) {
  const int rows = static_cast<int>(cost.rows()), cols = static_cast<int>(cost.cols());
  std::vector<int> result(static_cast<std::size_t>(rows), -1);
  if (rows == 0 || cols == 0) return result;
  // Square problem of size n, padded with zero-cost dummies; Kuhn-Munkres
  // with row/column potentials, 1-based (index 0 is the virtual start).
  const int n = std::max(rows, cols);
  for (Eigen::Index i = 0; i < cost.size(); ++i)
    if (!std::isfinite(cost.data()[i])) throw std::invalid_argument("OptimalAssignment: non-finite cost");
  auto c = [&](int i, int j) { return (i < rows && j < cols) ? cost(i, j) : 0.0; };
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(n + 1, 0), v(n + 1, 0);
  std::vector<int> match(n + 1, 0), way(n + 1, 0);  // match[j]: the row assigned to column j
  for (int i = 1; i <= n; ++i) {
    match[0] = i;
    int j0 = 0;
    std::vector<double> minv(n + 1, inf);
    std::vector<char> used(n + 1, 0);
    do {
      used[j0] = 1;
      const int i0 = match[j0];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= n; ++j) {
        if (used[j]) continue;
        const double cur = c(i0 - 1, j - 1) - u[i0] - v[j];
        if (cur < minv[j]) {
          minv[j] = cur;
          way[j] = j0;
        }
        if (minv[j] < delta) {
          delta = minv[j];
          j1 = j;
        }
      }
      for (int j = 0; j <= n; ++j) {
        if (used[j]) {
          u[match[j]] += delta;
          v[j] -= delta;
        } else {
          minv[j] -= delta;
        }
      }
      j0 = j1;
    } while (match[j0] != 0);
    do {
      const int j1 = way[j0];
      match[j0] = match[j1];
      j0 = j1;
    } while (j0 != 0);
  }
  for (int j = 1; j <= n; ++j) {
    const int i = match[j] - 1;
    if (i >= 0 && i < rows && j - 1 < cols) result[static_cast<std::size_t>(i)] = j - 1;
  }
  return result;
}

ThinPlateSpline::ThinPlateSpline(const std::vector<Eigen::Vector2d>& source, const std::vector<Eigen::Vector2d>& target,
                                 double lambda) {
  if (source.size() != target.size()) throw std::invalid_argument("ThinPlateSpline: unequal numbers of points");
  if (source.size() < 3) throw std::invalid_argument("ThinPlateSpline: needs at least 3 point pairs");
  if (!(lambda >= 0) || !std::isfinite(lambda)) throw std::invalid_argument("ThinPlateSpline: lambda must be >= 0");
  const int n = static_cast<int>(source.size());
  // [[K + lambda I, P], [P^T, 0]] [w; a] = [target; 0]   (C3), (C4)
  Eigen::MatrixXd L = Eigen::MatrixXd::Zero(n + 3, n + 3);
  Eigen::MatrixX2d rhs = Eigen::MatrixX2d::Zero(n + 3, 2);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) L(i, j) = Kernel((source[i] - source[j]).squaredNorm());
    L(i, i) += lambda;
    L(i, n) = L(n, i) = 1.0;
    L(i, n + 1) = L(n + 1, i) = source[i].x();
    L(i, n + 2) = L(n + 2, i) = source[i].y();
    rhs.row(i) = target[i].transpose();
  }
  const Eigen::MatrixX2d sol = L.fullPivLu().solve(rhs);
  if (!sol.allFinite()) throw std::invalid_argument("ThinPlateSpline: singular system (collinear points?)");
  source_ = source;
  w_ = sol.topRows(n);
  a_ = sol.bottomRows(3);
}

Eigen::Vector2d ThinPlateSpline::Evaluate(const Eigen::Vector2d& p, Eigen::Matrix2d* jacobian) const {
  if (source_.empty()) {
    if (jacobian) jacobian->setIdentity();
    return p;
  }
  Eigen::Vector2d out = a_.row(0).transpose() + p.x() * a_.row(1).transpose() + p.y() * a_.row(2).transpose();
  Eigen::Matrix2d j;
  j.col(0) = a_.row(1).transpose();
  j.col(1) = a_.row(2).transpose();
  for (std::size_t i = 0; i < source_.size(); ++i) {
    const Eigen::Vector2d d = p - source_[i];
    const double r2 = d.squaredNorm();
    if (!(r2 > 0)) continue;  // U and its gradient vanish at r = 0
    const double log_r2 = std::log(r2);
    const Eigen::Vector2d w = w_.row(static_cast<Eigen::Index>(i)).transpose();
    out += r2 * log_r2 * w;
    if (jacobian) j += w * (2 * (log_r2 + 1) * d).transpose();
  }
  if (jacobian) *jacobian = j;
  return out;
}

Eigen::Vector2d ThinPlateSpline::operator()(const Eigen::Vector2d& p) const { return Evaluate(p, nullptr); }

Eigen::Matrix2d ThinPlateSpline::Jacobian(const Eigen::Vector2d& p) const {
  Eigen::Matrix2d j;
  Evaluate(p, &j);
  return j;
}

ThinPlateSpline FitOutlineWarp(std::span<const EdgePoint> from, std::span<const EdgePoint> to,
                               const ShapeContextOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("ShapeContextOptions: " + why);
  const std::vector<Eigen::Vector2d> a = SampleOutline(from, options.points);
  const std::vector<Eigen::Vector2d> b = SampleOutline(to, options.points);
  if (a.size() < 3 || b.size() < 3) return ThinPlateSpline();  // too little outline: leave it
  Eigen::MatrixXd cost = ChiSquaredCosts(ShapeContexts(a, options), ShapeContexts(b, options));
  // Unequal counts: a square matrix whose extra rows/columns are dummies.
  const Eigen::Index n = std::max(cost.rows(), cost.cols());
  Eigen::MatrixXd square = Eigen::MatrixXd::Constant(n, n, options.dummy_cost);
  square.topLeftCorner(cost.rows(), cost.cols()) = cost;
  const std::vector<int> match = OptimalAssignment(square);
  std::vector<Eigen::Vector2d> src, dst;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const int j = match[i];
    if (j >= 0 && j < static_cast<int>(b.size())) {
      src.push_back(a[i]);
      dst.push_back(b[static_cast<std::size_t>(j)]);
    }
  }
  if (src.size() < 3) return ThinPlateSpline();
  const double alpha = MeanPairDistance(src);
  try {
    return ThinPlateSpline(src, dst, alpha * alpha * options.lambda0);
  } catch (const std::invalid_argument&) {
    return ThinPlateSpline();  // degenerate outline: leave it
  }
}

std::vector<EdgePoint> WarpPoints(std::span<const EdgePoint> points, const ThinPlateSpline& warp,
                                  int orientation_bins) {
  std::vector<EdgePoint> out;
  out.reserve(points.size());
  if (warp.identity()) {
    out.assign(points.begin(), points.end());
    return out;
  }
  std::unordered_set<std::uint64_t> seen;
  seen.reserve(2 * points.size());
  for (const EdgePoint& p : points) {
    const Eigen::Vector2d x(p.x, p.y);
    Eigen::Matrix2d j;
    const Eigen::Vector2d y = warp.Evaluate(x, &j);
    if (!y.allFinite() || std::abs(y.x()) > 32000 || std::abs(y.y()) > 32000) continue;
    EdgePoint q;
    q.x = static_cast<std::int16_t>(std::lround(y.x()));
    q.y = static_cast<std::int16_t>(std::lround(y.y()));
    // The gradient (the edge normal) at the bin centre, turned by J^-T.
    const double angle = (p.bin + 0.5) * std::numbers::pi / orientation_bins;
    const Eigen::Vector2d g = j.inverse().transpose() * Eigen::Vector2d(std::cos(angle), std::sin(angle));
    q.bin = static_cast<std::uint8_t>(g.allFinite() && g.norm() > 0
                                          ? exemplar::OrientationBin(std::atan2(g.y(), g.x()), orientation_bins)
                                          : p.bin);
    const std::uint64_t key = (static_cast<std::uint64_t>(static_cast<std::uint16_t>(q.x)) << 24) |
                              (static_cast<std::uint64_t>(static_cast<std::uint16_t>(q.y)) << 8) | q.bin;
    if (seen.insert(key).second) out.push_back(q);
  }
  return out;
}

double SymmetricChamfer(std::span<const EdgePoint> a, std::span<const EdgePoint> b) {
  if (a.empty() || b.empty()) return std::numeric_limits<double>::infinity();
  auto directed = [](std::span<const EdgePoint> from, std::span<const EdgePoint> to) {
    double sum = 0;
    for (const EdgePoint& p : from) {
      int best = std::numeric_limits<int>::max();
      for (const EdgePoint& q : to) {
        const int dx = p.x - q.x, dy = p.y - q.y;
        best = std::min(best, dx * dx + dy * dy);
      }
      sum += std::sqrt(static_cast<double>(best));
    }
    return sum / static_cast<double>(from.size());
  };
  return 0.5 * (directed(a, b) + directed(b, a));
}

std::string TreeAdaptationReport::ToString() const {
  std::ostringstream s;
  s.precision(3);
  if (warps == 0) {
    s << "tree adaptation: all " << rerendered << " exemplars re-rendered, " << seconds << " s";
    return s.str();
  }
  s << "tree adaptation: " << rerendered << " exemplars of levels 1-" << warp_level << " re-rendered ("
    << render_seconds << " s), " << warps << " level-" << warp_level << " warps applied to " << warped
    << " exemplars below (" << warp_seconds << " s), " << seconds << " s in all";
  if (checked > 0)
    s << "\ncheck on " << checked << " re-rendered exemplars below level " << warp_level << ": chamfer error " << chamfer_adapted
      << " px adapted, " << chamfer_unadapted << " px not adapted ("
      << (chamfer_adapted > 0 ? chamfer_unadapted / chamfer_adapted : 0.0) << "x), " << check_seconds << " s";
  return s.str();
}

TreeData AdaptTree(const ExemplarTree& tree, const sq::BodyShape& shape, const TreeAdaptationOptions& options,
                   TreeAdaptationReport* report, const TreeAdaptationProgress& progress) {
  std::string why;
  if (!options.shape_context.IsValid(&why)) throw std::invalid_argument("tree adaptation: " + why);
  if (!shape.IsValid(&why)) throw std::invalid_argument("tree adaptation: shape: " + why);
  if (tree.num_levels() < 2) throw std::invalid_argument("tree adaptation: the tree needs at least 2 levels");
  const bool rerender = options.method == TreeAdaptationOptions::Method::kRerender;
  const int warp_level = rerender ? tree.num_levels()
                                  : (options.warp_level == 0 ? tree.num_levels() - 1 : options.warp_level);
  if (!rerender && (warp_level < 1 || warp_level >= tree.num_levels()))
    throw std::invalid_argument("tree adaptation: warp_level " + std::to_string(options.warp_level) +
                                " outside 1.." + std::to_string(tree.num_levels() - 1));
  std::optional<tbb::global_control> threads;
  if (options.threads > 0) threads.emplace(tbb::global_control::max_allowed_parallelism, options.threads);
  auto say = [&](const std::string& stage, int done, int total) {
    if (progress) progress(stage, done, total);
  };
  const auto t0 = Clock::now();
  const exemplar::TreeBuildOptions build = exemplar::BuildOptionsOf(tree);
  const exemplar::PoseSpace space(build.pose_space, shape);
  const exemplar::ExemplarRenderer renderer(shape, build.view);
  const int bins = build.view.orientation_bins;
  const auto nodes = tree.nodes();
  std::vector<std::vector<EdgePoint>> points(nodes.size());

  // 1. Levels 1..warp_level re-rendered.
  const std::uint32_t top_end = tree.level_begin(warp_level + 1);
  const std::string render_stage = "re-rendering levels 1-" + std::to_string(warp_level);
  say(render_stage, 0, static_cast<int>(top_end));
  tbb::parallel_for(std::uint32_t{0}, top_end, [&](std::uint32_t i) {
    points[i] = renderer.Render(space.PoseOf(nodes[i].prototype_key));
  });
  say(render_stage, static_cast<int>(top_end), static_cast<int>(top_end));
  const double render_seconds = Since(t0);
  const auto t_warp = Clock::now();

  // 2. A warp per node of the warp level, applied to its descendants.
  const auto level2 = rerender ? std::span<const TreeNode>() : tree.level(warp_level);
  int warped = 0;
  std::vector<int> warped_per_node(level2.size(), 0);
  say("warping the sub-trees", 0, static_cast<int>(level2.size()));
  tbb::parallel_for(std::size_t{0}, level2.size(), [&](std::size_t k) {
    const TreeNode& n = level2[k];
    const std::uint32_t index = tree.index_of(n);
    const ThinPlateSpline warp = FitOutlineWarp(tree.points(n), points[index], options.shape_context);
    std::vector<std::uint32_t> below;
    Descendants(tree, n, &below);
    for (std::uint32_t d : below) points[d] = WarpPoints(tree.points(nodes[d]), warp, bins);
    warped_per_node[k] = static_cast<int>(below.size());
  });
  for (int w : warped_per_node) warped += w;
  say("warping the sub-trees", static_cast<int>(level2.size()), static_cast<int>(level2.size()));
  const double warp_seconds = Since(t_warp);

  TreeData data = tree.ToData();
  data.points.clear();
  for (std::size_t i = 0; i < nodes.size(); ++i) {
    data.nodes[i].first_point = static_cast<std::uint32_t>(data.points.size());
    data.nodes[i].num_points = static_cast<std::uint32_t>(points[i].size());
    data.points.insert(data.points.end(), points[i].begin(), points[i].end());
  }
  const std::uint64_t from_hash = data.shape_hash;
  data.shape_hash = exemplar::ShapeHash(shape);
  nlohmann::json params = nlohmann::json::parse(data.build_parameters_json);
  params["adapted"] = {{"from_shape_hash", std::to_string(from_hash)},
                       {"method", rerender ? std::string("every exemplar re-rendered")
                                           : "levels 1-" + std::to_string(warp_level) +
                                                 " re-rendered; shape-context + thin-plate-spline warps of level " +
                                                 std::to_string(warp_level) + " applied to their sub-trees"},
                       {"shape_context_points", options.shape_context.points},
                       {"lambda0", options.shape_context.lambda0}};
  data.build_parameters_json = params.dump();
  const double seconds = Since(t0);

  TreeAdaptationReport rep;
  rep.warp_level = warp_level;
  rep.rerendered = static_cast<int>(top_end);
  rep.warps = static_cast<int>(level2.size());
  rep.warped = warped;
  rep.seconds = seconds;
  rep.render_seconds = render_seconds;
  rep.warp_seconds = warp_seconds;
  // 3. Check against re-rendered exemplars below level 2.
  const std::uint32_t below_begin = top_end, total = static_cast<std::uint32_t>(nodes.size());
  if (options.check_nodes > 0 && total > below_begin) {
    const auto t1 = Clock::now();
    std::mt19937 rng(options.seed);
    std::vector<std::uint32_t> pick(total - below_begin);
    for (std::uint32_t i = 0; i < pick.size(); ++i) pick[i] = below_begin + i;
    std::shuffle(pick.begin(), pick.end(), rng);
    pick.resize(std::min<std::size_t>(pick.size(), static_cast<std::size_t>(options.check_nodes)));
    std::vector<double> adapted(pick.size()), unadapted(pick.size());
    say("checking against re-rendered exemplars", 0, static_cast<int>(pick.size()));
    tbb::parallel_for(std::size_t{0}, pick.size(), [&](std::size_t k) {
      const std::uint32_t i = pick[k];
      const std::vector<EdgePoint> truth = renderer.Render(space.PoseOf(nodes[i].prototype_key));
      adapted[k] = SymmetricChamfer(points[i], truth);
      unadapted[k] = SymmetricChamfer(tree.points(nodes[i]), truth);
    });
    int counted = 0;
    for (std::size_t k = 0; k < pick.size(); ++k) {
      if (!std::isfinite(adapted[k]) || !std::isfinite(unadapted[k])) continue;
      rep.chamfer_adapted += adapted[k];
      rep.chamfer_unadapted += unadapted[k];
      ++counted;
    }
    if (counted > 0) {
      rep.chamfer_adapted /= counted;
      rep.chamfer_unadapted /= counted;
    }
    rep.checked = counted;
    rep.check_seconds = Since(t1);
    say("checking against re-rendered exemplars", static_cast<int>(pick.size()), static_cast<int>(pick.size()));
  }
  if (report) *report = rep;
  return data;
}

}  // namespace mvpose::adapt
