#include "mvpose/adapt/shape_adaptation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <deque>
#include <exception>
#include <functional>
#include <limits>
#include <memory>
#include <random>
#include <stdexcept>

#include <nlopt.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/raycaster.h"

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;
constexpr int kP = sq::SuperquadricParams::kNumParams;
constexpr int kPoseDim = sq::kFullBodyPoseDim;

// The hard box inside which a shape vector is a valid body
// (sq::SuperquadricParams::IsValid) with some margin. Squareness stays in
// the method's (0, 1] (method/superquadric.md), the range the shape file
// format accepts, so that every adapted shape can be written and read.
constexpr double kMinExtent = 0.005, kMaxExtent = 1.0;
constexpr double kMinSquareness = 0.05, kMaxSquareness = 1.0;
constexpr double kMaxTaper = 0.95;

void HardShapeBox(int i, double* lo, double* hi) {
  const int k = i % kP;
  if (k < 3) {
    *lo = kMinExtent;
    *hi = kMaxExtent;
  } else if (k < 5) {
    *lo = kMinSquareness;
    *hi = kMaxSquareness;
  } else {
    *lo = -kMaxTaper;
    *hi = kMaxTaper;
  }
}

void ClampShape(Eigen::VectorXd* q) {
  for (int i = 0; i < kShapeDim; ++i) {
    double lo, hi;
    HardShapeBox(i, &lo, &hi);
    (*q)[i] = std::clamp((*q)[i], lo, hi);
  }
}

// Free-parameter masks: 1 for optimised entries.
Eigen::VectorXd PoseMask(int num_frames) {
  Eigen::VectorXd m = Eigen::VectorXd::Zero(ShapeAdaptationDim(num_frames));
  for (int f = 0; f < num_frames; ++f) {
    m.segment(kShapeDim + kPoseDim * f, kPoseDim).setOnes();
    m[kShapeDim + kPoseDim * f + pi::kHeadTheta] = 0;
  }
  return m;
}
Eigen::VectorXd ShapeMask(int num_frames) {
  Eigen::VectorXd m = Eigen::VectorXd::Zero(ShapeAdaptationDim(num_frames));
  m.head(kShapeDim).setOnes();
  return m;
}

Eigen::VectorXd TypicalSteps(const ShapeAdaptationOptions& o, int num_frames) {
  Eigen::VectorXd d(ShapeAdaptationDim(num_frames));
  for (int i = 0; i < kShapeDim; ++i) d[i] = (i % kP < 3) ? o.extent_step : o.form_step;
  for (int f = 0; f < num_frames; ++f) {
    const int base = kShapeDim + kPoseDim * f;
    d.segment(base, 3).setConstant(o.position_step);
    d.segment(base + 3, kPoseDim - 3).setConstant(o.angle_step);
    d[base + pi::kHeadTheta] = 0;
  }
  return d;
}

std::vector<double> SpacingLevels(const ShapeAdaptationOptions& o) {
  std::vector<double> levels;
  for (int l = 0; l < o.spacing_levels; ++l) {
    const double t = o.spacing_levels == 1 ? 1.0 : static_cast<double>(l) / (o.spacing_levels - 1);
    levels.push_back(o.spacing_coarse + t * (o.spacing_fine - o.spacing_coarse));
  }
  return levels;
}

ShapeObjectiveOptions ObjectiveOptions(const ShapeAdaptationOptions& o) {
  ShapeObjectiveOptions oo = o.objective;
  oo.texture_weight = o.lambda_texture;
  oo.penalty_weight = o.mu_penalty;
  oo.vertex_spacing = o.spacing_coarse;
  return oo;
}

void FillResult(const Eigen::VectorXd& q, ShapeAdaptationResult* r) {
  sq::BodyShape::Vector s;
  UnpackShapeAndPoses(q, &s, &r->poses);
  r->shape = sq::BodyShape::FromVector(s);
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Runs fn inside a task arena of `threads` workers (0: the default).
template <typename F>
void InArena(int threads, F&& fn) {
  if (threads > 0) {
    tbb::task_arena arena(threads);
    arena.execute(fn);
  } else {
    fn();
  }
}

// ---------------------------------------------------------------------------
// NLopt glue: a std::function objective, exceptions carried across the C
// callback.

struct NloptProblem {
  std::function<double(const double* x, double* grad)> f;
  std::exception_ptr error;
  nlopt_opt opt = nullptr;
};

double NloptCallback(unsigned /*n*/, const double* x, double* grad, void* data) {
  auto* p = static_cast<NloptProblem*>(data);
  try {
    return p->f(x, grad);
  } catch (...) {
    p->error = std::current_exception();
    nlopt_force_stop(p->opt);
    return std::numeric_limits<double>::max();
  }
}

// Minimises over the free entries `index` of q (in place); returns the
// evaluations used.
int RunNlopt(
    nlopt_algorithm algorithm, Eigen::VectorXd* q, const std::vector<int>& index,
    const std::vector<double>& lower, const std::vector<double>& upper,
    const std::vector<double>& initial_step, int max_evaluations, double xtol_abs,
    const std::function<double(const Eigen::VectorXd& q, Eigen::VectorXd* gradient)>& objective) {
  if (max_evaluations <= 0) return 0;
  const unsigned n = static_cast<unsigned>(index.size());
  NloptProblem problem;
  problem.opt = nlopt_create(algorithm, n);
  if (problem.opt == nullptr) throw std::runtime_error("AdaptShape: nlopt_create failed");
  std::unique_ptr<std::remove_pointer_t<nlopt_opt>, void (*)(nlopt_opt)> guard(problem.opt,
                                                                               nlopt_destroy);
  int evaluations = 0;
  Eigen::VectorXd work = *q;
  Eigen::VectorXd full_gradient;
  // The best point evaluated (NLopt may overrun maxeval by a few
  // evaluations inside a line search; the cap is enforced here).
  Eigen::VectorXd best = *q;
  double best_value = std::numeric_limits<double>::infinity();
  problem.f = [&](const double* x, double* grad) {
    if (evaluations >= max_evaluations) {
      // NLopt checks the forced stop between iterations only: answer the
      // remaining calls of this iteration without evaluating.
      nlopt_force_stop(problem.opt);
      if (grad != nullptr) std::fill(grad, grad + n, 0.0);
      return best_value;
    }
    for (unsigned k = 0; k < n; ++k) work[index[k]] = x[k];
    ++evaluations;
    const double value = objective(work, grad != nullptr ? &full_gradient : nullptr);
    if (grad != nullptr) {
      for (unsigned k = 0; k < n; ++k) grad[k] = full_gradient[index[k]];
    }
    if (value < best_value) {
      best_value = value;
      best = work;
    }
    if (evaluations >= max_evaluations) nlopt_force_stop(problem.opt);
    return value;
  };
  nlopt_set_min_objective(problem.opt, NloptCallback, &problem);
  nlopt_set_lower_bounds(problem.opt, lower.data());
  nlopt_set_upper_bounds(problem.opt, upper.data());
  if (!initial_step.empty()) nlopt_set_initial_step(problem.opt, initial_step.data());
  nlopt_set_maxeval(problem.opt, max_evaluations);
  nlopt_set_xtol_abs1(problem.opt, xtol_abs);
  std::vector<double> x(n);
  for (unsigned k = 0; k < n; ++k) x[k] = std::clamp((*q)[index[k]], lower[k], upper[k]);
  double value = 0;
  const nlopt_result rc = nlopt_optimize(problem.opt, x.data(), &value);
  if (problem.error) std::rethrow_exception(problem.error);
  if (rc == NLOPT_INVALID_ARGS || rc == NLOPT_OUT_OF_MEMORY) {
    throw std::runtime_error("AdaptShape: NLopt failed (" +
                             std::string(nlopt_result_to_string(rc)) + ")");
  }
  if (evaluations > 0) *q = best;
  return evaluations;
}

void FreeIndexAndBounds(int num_frames, std::vector<int>* index, std::vector<double>* lower,
                        std::vector<double>* upper) {
  const Eigen::VectorXd mask = ShapeMask(num_frames) + PoseMask(num_frames);
  for (int i = 0; i < mask.size(); ++i) {
    if (mask[i] == 0) continue;
    index->push_back(i);
    double lo = -HUGE_VAL, hi = HUGE_VAL;
    if (i < kShapeDim) HardShapeBox(i, &lo, &hi);
    lower->push_back(lo);
    upper->push_back(hi);
  }
}

// ---------------------------------------------------------------------------
// SMD

void RunSmd(ShapeObjective* objective, const ShapeAdaptationOptions& o, Eigen::VectorXd* q,
            ShapeAdaptationResult* result) {
  const int num_frames = objective->num_frames();
  const Eigen::VectorXd shape_mask = ShapeMask(num_frames);
  const Eigen::VectorXd pose_mask = PoseMask(num_frames);
  std::mt19937 rng(o.seed);
  Eigen::VectorXd step_sizes;  // a, carried between blocks
  const std::vector<double> levels = SpacingLevels(o);
  int budget = o.max_iterations;
  for (std::size_t level = 0; level < levels.size() && budget > 0; ++level) {
    objective->set_vertex_spacing(levels[level]);
    const int remaining_levels = static_cast<int>(levels.size() - level);
    int level_budget = level + 1 == levels.size() ? budget : budget / remaining_levels;
    if (step_sizes.size() == 0) {
      objective->Linearize(*q);
      Eigen::VectorXd g0;
      objective->Evaluate(*q, &g0);
      const Eigen::VectorXd free = shape_mask + pose_mask;
      step_sizes = StochasticMetaDescent::StepSizesForDisplacement(
          TypicalSteps(o, num_frames), g0.cwiseProduct(free), o.step_energy_scale);
    }
    bool previous_block_converged = false;
    bool shape_block = true;
    result->converged = false;
    while (level_budget > 0) {
      const Eigen::VectorXd& mask = shape_block ? shape_mask : pose_mask;
      SmdOptions so = o.smd;
      so.max_iterations = std::min(o.block_iterations, level_budget);
      so.gradient_tolerance = o.gradient_tolerance;
      const StochasticMetaDescent smd(so);
      bool step_converged = false;
      std::deque<Eigen::VectorXd> history{*q};
      auto f = [&](const Eigen::VectorXd& x, Eigen::VectorXd* gradient) {
        objective->Linearize(x, &rng, o.vertex_fraction);
        const double value =
            objective->Evaluate(x, gradient, nullptr,
                                shape_block ? ShapeObjective::GradientBlocks::kShapeOnly
                                            : ShapeObjective::GradientBlocks::kPosesOnly);
        *gradient = gradient->cwiseProduct(mask);
        result->trace.push_back(value);
        return value;
      };
      auto callback = [&](int /*iteration*/, Eigen::VectorXd* x) {
        ClampShape(x);
        double max_move = 0;
        for (const Eigen::VectorXd& past : history)
          max_move = std::max(max_move, (*x - past).norm());
        history.push_back(*x);
        if (static_cast<int>(history.size()) > o.step_window + 1) history.pop_front();
        if (static_cast<int>(history.size()) == o.step_window + 1 && max_move < o.step_tolerance) {
          step_converged = true;
          return false;
        }
        return true;
      };
      const StochasticMetaDescent::Result r =
          smd.Minimize(f, *q, step_sizes.cwiseProduct(mask), callback);
      *q = r.x;
      ClampShape(q);
      // Keep the adapted step sizes of this block's parameters.
      for (int i = 0; i < q->size(); ++i) {
        if (mask[i] != 0) step_sizes[i] = r.step_sizes[i];
      }
      result->iterations += r.iterations;
      budget -= std::max(1, r.iterations);
      level_budget -= std::max(1, r.iterations);
      const bool converged = r.converged || step_converged;
      if (converged && previous_block_converged) {
        result->converged = true;
        break;
      }
      previous_block_converged = converged;
      shape_block = !shape_block;
    }
  }
}

// ---------------------------------------------------------------------------
// Silhouette costs for the simplex baseline.

// Poses a model of shape `shape` (one raycaster per evaluation: the shape
// changes every time) and scores it against the frames.
class SilhouetteCost {
 public:
  SilhouetteCost(const std::vector<AdaptationFrame>& frames,
                 const std::vector<std::vector<cv::Mat1b>>* silhouettes,
                 const ShapeAdaptationOptions& options)
      : frames_(frames), silhouettes_(silhouettes), options_(options) {}

  double operator()(const Eigen::VectorXd& q) const {
    sq::BodyShape::Vector s;
    std::vector<sq::FullBodyPose> poses;
    UnpackShapeAndPoses(q, &s, &poses);
    const sq::BodyShape shape = sq::BodyShape::FromVector(s);
    std::string why;
    if (!shape.IsValid(&why)) return std::numeric_limits<double>::max();
    sq::RaycasterOptions ro;
    ro.mesh_spacing = options_.objective.contour.raycaster_mesh_spacing;
    const sq::Raycaster raycaster(shape, ro);
    const int num_frames = static_cast<int>(frames_.size());
    std::vector<double> frame_cost(num_frames, 0.0);
    tbb::parallel_for(0, num_frames, [&](int i) {
      const auto scene = raycaster.NewScene(sq::PoseBody(shape, poses[i]));
      double sum = 0;
      for (std::size_t c = 0; c < frames_[i].views.size(); ++c) {
        sum += silhouettes_ != nullptr ? Overlap(*scene, i, static_cast<int>(c))
                                       : Chamfer(*scene, i, static_cast<int>(c));
      }
      frame_cost[i] = sum / static_cast<double>(std::max<std::size_t>(1, frames_[i].views.size()));
    });
    double cost = 0;
    for (double c : frame_cost) cost += c;
    cost /= num_frames;
    double penalty = ShapePenalty(options_.objective.shape_prior, s);
    for (const sq::FullBodyPose& p : poses)
      penalty += PosePenalty(options_.objective.pose_bounds, p);
    return cost + options_.mu_penalty * penalty;
  }

 private:
  // Mean DT over the model's outline pixels (truncation if none is seen).
  double Chamfer(const sq::Raycaster::Scene& scene, int i, int c) const {
    const DistanceMap& map = frames_[i].views[c].distance;
    const sq::View view = sq::View::Perspective(*map.camera);
    const std::vector<Eigen::Vector2i> outline = scene.Outline(view, scene.BoundingRect(view));
    if (outline.empty()) return map.truncation;
    double sum = 0;
    for (const Eigen::Vector2i& p : outline) sum += map.Lookup(p.cast<double>());
    return sum / static_cast<double>(outline.size());
  }
  // Balan & Black: 1/2 (|M \ S| / |M| + |S \ M| / |S|).
  double Overlap(const sq::Raycaster::Scene& scene, int i, int c) const {
    const cv::Mat1b& target = (*silhouettes_)[i][c];
    const sq::View view = sq::View::Perspective(*frames_[i].views[c].distance.camera);
    const sq::RoiImage<std::uint8_t> model = scene.Silhouette(view, scene.BoundingRect(view));
    const double target_area = static_cast<double>(cv::countNonZero(target));
    double model_area = 0, model_outside = 0, overlap = 0;
    for (int y = model.roi.y; y < model.roi.y_end(); ++y) {
      for (int x = model.roi.x; x < model.roi.x_end(); ++x) {
        if (model.at(x, y) == 0) continue;
        ++model_area;
        if (target(y, x) != 0) {
          ++overlap;
        } else {
          ++model_outside;
        }
      }
    }
    const double a = model_area > 0 ? model_outside / model_area : 1.0;
    const double b = target_area > 0 ? (target_area - overlap) / target_area : 0.0;
    return 0.5 * (a + b);
  }

  const std::vector<AdaptationFrame>& frames_;
  const std::vector<std::vector<cv::Mat1b>>* silhouettes_;
  const ShapeAdaptationOptions& options_;
};

ShapeAdaptationResult Adapt(const sq::BodyShape& initial,
                            const std::vector<AdaptationFrame>& frames,
                            const std::vector<std::vector<cv::Mat1b>>* silhouettes,
                            const ShapeAdaptationOptions& options, ShapeOptimizer optimizer) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::clock_t cpu0 = std::clock();
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("AdaptShape: options: " + why);
  if (!initial.IsValid(&why)) throw std::invalid_argument("AdaptShape: initial shape: " + why);
  ShapeObjective objective(frames, ObjectiveOptions(options));
  const int num_frames = objective.num_frames();
  ShapeAdaptationResult result;
  Eigen::VectorXd q = objective.InitialParameters(initial);
  InArena(options.threads, [&] {
    objective.set_vertex_spacing(options.spacing_fine);
    result.objective_before = objective.EvaluateFull(q, &result.terms_before);
    switch (optimizer) {
      case ShapeOptimizer::kSmd:
        RunSmd(&objective, options, &q, &result);
        break;
      case ShapeOptimizer::kLbfgs: {
        std::vector<int> index;
        std::vector<double> lower, upper;
        FreeIndexAndBounds(num_frames, &index, &lower, &upper);
        const std::vector<double> levels = SpacingLevels(options);
        int budget = options.max_iterations;
        for (std::size_t l = 0; l < levels.size() && budget > 0; ++l) {
          objective.set_vertex_spacing(levels[l]);
          const int level_budget =
              l + 1 == levels.size() ? budget : budget / static_cast<int>(levels.size() - l);
          const int used =
              RunNlopt(NLOPT_LD_LBFGS, &q, index, lower, upper, {}, level_budget,
                       options.step_tolerance, [&](const Eigen::VectorXd& x, Eigen::VectorXd* g) {
                         objective.Linearize(x);
                         const double v = objective.Evaluate(x, g);
                         result.trace.push_back(v);
                         return v;
                       });
          result.iterations += used;
          budget -= used;
        }
        break;
      }
      case ShapeOptimizer::kSimplex: {
        std::vector<int> index;
        std::vector<double> lower, upper;
        FreeIndexAndBounds(num_frames, &index, &lower, &upper);
        const Eigen::VectorXd steps =
            options.simplex_step_factor * TypicalSteps(options, num_frames);
        std::vector<double> initial_step;
        for (int i : index) initial_step.push_back(steps[i]);
        const SilhouetteCost cost(frames, silhouettes, options);
        result.baseline_cost_before = cost(q);
        result.iterations = RunNlopt(NLOPT_LN_NELDERMEAD, &q, index, lower, upper, initial_step,
                                     options.simplex_max_evaluations, options.step_tolerance,
                                     [&](const Eigen::VectorXd& x, Eigen::VectorXd*) {
                                       const double v = cost(x);
                                       result.trace.push_back(v);
                                       return v;
                                     });
        result.baseline_cost_after = cost(q);
        break;
      }
    }
    ClampShape(&q);
    objective.set_vertex_spacing(options.spacing_fine);
    result.objective_after = objective.EvaluateFull(q, &result.terms_after);
  });
  FillResult(q, &result);
  result.seconds = Seconds(t0);
  result.cpu_seconds = static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
  return result;
}

}  // namespace

std::string_view Name(ShapeOptimizer optimizer) {
  switch (optimizer) {
    case ShapeOptimizer::kSmd: return "smd";
    case ShapeOptimizer::kLbfgs: return "lbfgs";
    case ShapeOptimizer::kSimplex: return "simplex";
  }
  return "unknown";
}

ShapeOptimizer ParseShapeOptimizer(std::string_view text) {
  for (ShapeOptimizer o : {ShapeOptimizer::kSmd, ShapeOptimizer::kLbfgs, ShapeOptimizer::kSimplex})
    if (text == Name(o)) return o;
  throw std::invalid_argument("shape optimiser \"" + std::string(text) + "\": expected smd, lbfgs or simplex");
}

bool ShapeAdaptationOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (!(std::isfinite(lambda_texture) && lambda_texture >= 0))
    return fail("lambda_texture must be >= 0");
  if (!(std::isfinite(mu_penalty) && mu_penalty >= 0)) return fail("mu_penalty must be >= 0");
  if (block_iterations < 1) return fail("block_iterations must be >= 1");
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  if (!(std::isfinite(spacing_coarse) && spacing_coarse > 0))
    return fail("spacing_coarse must be > 0");
  if (!(std::isfinite(spacing_fine) && spacing_fine > 0)) return fail("spacing_fine must be > 0");
  if (spacing_levels < 1) return fail("spacing_levels must be >= 1");
  if (!(vertex_fraction > 0 && vertex_fraction <= 1))
    return fail("vertex_fraction must be in (0, 1]");
  if (!(gradient_tolerance >= 0)) return fail("gradient_tolerance must be >= 0");
  if (!(step_tolerance >= 0)) return fail("step_tolerance must be >= 0");
  if (step_window < 1) return fail("step_window must be >= 1");
  if (threads < 0) return fail("threads must be >= 0");
  std::string sub;
  if (!smd.IsValid(&sub)) return fail("smd: " + sub);
  for (double s : {extent_step, form_step, position_step, angle_step}) {
    if (!(std::isfinite(s) && s >= 0)) return fail("typical steps must be finite and >= 0");
  }
  if (!(std::isfinite(step_energy_scale) && step_energy_scale > 0))
    return fail("step_energy_scale must be > 0");
  if (simplex_max_evaluations < 0) return fail("simplex_max_evaluations must be >= 0");
  if (!(std::isfinite(simplex_step_factor) && simplex_step_factor > 0)) {
    return fail("simplex_step_factor must be > 0");
  }
  ShapeObjectiveOptions oo = objective;
  oo.texture_weight = lambda_texture;
  oo.penalty_weight = mu_penalty;
  oo.vertex_spacing = spacing_fine;
  if (!oo.IsValid(&sub)) return fail("objective: " + sub);
  return true;
}

ShapeAdaptationResult AdaptShape(const sq::BodyShape& initial,
                                 const std::vector<AdaptationFrame>& frames,
                                 const ShapeAdaptationOptions& options) {
  return Adapt(initial, frames, nullptr, options, options.optimizer);
}

ShapeAdaptationResult AdaptShapeSimplex(const sq::BodyShape& initial,
                                        const std::vector<AdaptationFrame>& frames,
                                        const std::vector<std::vector<cv::Mat1b>>& silhouettes,
                                        const ShapeAdaptationOptions& options) {
  if (silhouettes.size() != frames.size()) {
    throw std::invalid_argument("AdaptShapeSimplex: " + std::to_string(silhouettes.size()) +
                                " silhouette sets for " + std::to_string(frames.size()) +
                                " frames");
  }
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (silhouettes[i].size() != frames[i].views.size()) {
      throw std::invalid_argument("AdaptShapeSimplex: silhouettes[" + std::to_string(i) + "] has " +
                                  std::to_string(silhouettes[i].size()) + " views, expected " +
                                  std::to_string(frames[i].views.size()));
    }
    for (std::size_t c = 0; c < silhouettes[i].size(); ++c) {
      const cv::Mat1b& s = silhouettes[i][c];
      const sq::Camera* camera = frames[i].views[c].distance.camera;
      if (camera == nullptr || s.cols != camera->width() || s.rows != camera->height()) {
        throw std::invalid_argument("AdaptShapeSimplex: silhouettes[" + std::to_string(i) + "][" +
                                    std::to_string(c) +
                                    "] must have the size of its camera's image");
      }
    }
  }
  return Adapt(initial, frames, &silhouettes, options, ShapeOptimizer::kSimplex);
}

}  // namespace mvpose::adapt
