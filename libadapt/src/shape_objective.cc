#include "mvpose/adapt/shape_objective.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

#include <tbb/parallel_for.h>

#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/raycaster.h"
#include "mvpose/sq/superquadric.h"

namespace mvpose::adapt {
namespace {

constexpr int kP = sq::SuperquadricParams::kNumParams;
constexpr int kPoseDim = sq::kFullBodyPoseDim;
using Vector25 = Eigen::Matrix<double, kPoseDim, 1>;
using Vector63 = sq::BodyShape::Vector;
using PoseJacobian = Eigen::Matrix<double, 3, kPoseDim>;
using ShapeJacobian = Eigen::Matrix<double, 3, kShapeDim>;

// d E / d X of the vertices of one frame, gathered per part so that the
// chain Jacobians are needed once per part (as in ContourObjective):
//   sum_v dE/dX_v J_pose(X_v) = g^T J_pose(X0) + axis_d . sum_v (X_v - X0) x dE/dX_v
//   sum_v dE/dX_v J_shape(X_v) = g^T J_centre + sum_v (R^T dE/dX_v)^T dzeta_v/ds.
struct FrameAccumulator {
  std::array<Eigen::Vector3d, sq::kNumFullBodyParts> g;
  std::array<Eigen::Vector3d, sq::kNumFullBodyParts> m;
  std::array<bool, sq::kNumFullBodyParts> touched{};
  Eigen::Matrix<double, kP, sq::kNumPartTypes> primitive;  // per part type, d E / d s

  bool with_shape = true;  // accumulate d E / d s (the expensive part)

  void Reset(bool shape) {
    with_shape = shape;
    touched.fill(false);
    primitive.setZero();
  }
  void Add(const sq::PosedBody& body, int part, const sq::SuperquadricParams& s,
           const Eigen::Vector2d& uv, const Eigen::Vector3d& X, const Eigen::Vector3d& d_e_d_x) {
    if (!touched[part]) {
      touched[part] = true;
      g[part].setZero();
      m[part].setZero();
    }
    const Eigen::Isometry3d& world_from_primitive = body.world_from_primitive[part];
    g[part] += d_e_d_x;
    m[part] += (X - world_from_primitive.translation()).cross(d_e_d_x);
    if (!with_shape) return;
    const Eigen::Vector3d d_e_d_local = world_from_primitive.linear().transpose() * d_e_d_x;
    const int type = static_cast<int>(sq::TypeOf(static_cast<sq::Part>(part)));
    primitive.col(type) +=
        sq::SurfacePointJacobianWrtParams(s, uv[0], uv[1]).transpose() * d_e_d_local;
  }
  void Merge(const FrameAccumulator& other) {
    for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
      if (!other.touched[p]) continue;
      if (!touched[p]) {
        touched[p] = true;
        g[p].setZero();
        m[p].setZero();
      }
      g[p] += other.g[p];
      m[p] += other.m[p];
    }
    primitive += other.primitive;
  }
};

// Bilinear colour look-up on the DT index grid of `grid`, clamped to the
// image (replicated border); *d_value_d_pixel (2 x 3) in original pixels.
Eigen::Vector3d LookupColour(const cv::Mat3f& image, const DistanceMap& grid,
                             const Eigen::Vector2d& pixel,
                             Eigen::Matrix<double, 2, 3>* d_value_d_pixel) {
  const Eigen::Vector2d idx = grid.ToIndex(pixel);
  const double max_x = image.cols - 1, max_y = image.rows - 1;
  const bool clamp_x = !(idx.x() > 0 && idx.x() < max_x);
  const bool clamp_y = !(idx.y() > 0 && idx.y() < max_y);
  const double x = std::clamp(std::isfinite(idx.x()) ? idx.x() : 0.0, 0.0, max_x);
  const double y = std::clamp(std::isfinite(idx.y()) ? idx.y() : 0.0, 0.0, max_y);
  const int x0 = std::min(static_cast<int>(std::floor(x)), std::max(0, image.cols - 2));
  const int y0 = std::min(static_cast<int>(std::floor(y)), std::max(0, image.rows - 2));
  const int x1 = std::min(x0 + 1, image.cols - 1);
  const int y1 = std::min(y0 + 1, image.rows - 1);
  const double fx = x - x0, fy = y - y0;
  Eigen::Vector3d value;
  Eigen::Matrix<double, 2, 3> d;
  for (int h = 0; h < 3; ++h) {
    const double t00 = image(y0, x0)[h], t10 = image(y0, x1)[h];
    const double t01 = image(y1, x0)[h], t11 = image(y1, x1)[h];
    value[h] =
        (1 - fx) * (1 - fy) * t00 + fx * (1 - fy) * t10 + (1 - fx) * fy * t01 + fx * fy * t11;
    d(0, h) = clamp_x ? 0.0 : grid.scale * ((1 - fy) * (t10 - t00) + fy * (t11 - t01));
    d(1, h) = clamp_y ? 0.0 : grid.scale * ((1 - fx) * (t01 - t00) + fx * (t11 - t10));
  }
  if (d_value_d_pixel != nullptr) *d_value_d_pixel = d;
  return value;
}

bool InsideGrid(const cv::Mat3f& image, const DistanceMap& grid, const Eigen::Vector2d& pixel) {
  const Eigen::Vector2d idx = grid.ToIndex(pixel);
  return idx.x() >= 0 && idx.y() >= 0 && idx.x() <= image.cols - 1 && idx.y() <= image.rows - 1;
}

}  // namespace

Eigen::VectorXd PackShapeAndPoses(const sq::BodyShape& shape,
                                  std::span<const sq::FullBodyPose> poses) {
  Eigen::VectorXd q(ShapeAdaptationDim(static_cast<int>(poses.size())));
  q.head<kShapeDim>() = shape.AsVector();
  for (std::size_t i = 0; i < poses.size(); ++i) {
    q.segment<kPoseDim>(kShapeDim + kPoseDim * static_cast<int>(i)) = poses[i].vector();
  }
  return q;
}

void UnpackShapeAndPoses(const Eigen::VectorXd& q, sq::BodyShape::Vector* shape,
                         std::vector<sq::FullBodyPose>* poses) {
  if (q.size() < kShapeDim || (q.size() - kShapeDim) % kPoseDim != 0) {
    throw std::invalid_argument("UnpackShapeAndPoses: q has size " + std::to_string(q.size()) +
                                ", expected 63 + 25 F");
  }
  const int frames = static_cast<int>((q.size() - kShapeDim) / kPoseDim);
  if (shape != nullptr) *shape = q.head<kShapeDim>();
  if (poses != nullptr) {
    poses->resize(frames);
    for (int i = 0; i < frames; ++i)
      (*poses)[i] = sq::FullBodyPose(Vector25(q.segment<kPoseDim>(kShapeDim + kPoseDim * i)));
  }
}

bool ShapeObjectiveOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (!(std::isfinite(vertex_spacing) && vertex_spacing > 0))
    return fail("vertex_spacing must be > 0");
  if (!(std::isfinite(texture_weight) && texture_weight >= 0))
    return fail("texture_weight must be >= 0");
  if (!(std::isfinite(penalty_weight) && penalty_weight >= 0))
    return fail("penalty_weight must be >= 0");
  if (!(std::isfinite(outline_weight) && outline_weight >= 0))
    return fail("outline_weight must be >= 0");
  if (!(texture_min_cos >= 0 && texture_min_cos < 1))
    return fail("texture_min_cos must be in [0, 1)");
  if (!(std::isfinite(resample_tolerance) && resample_tolerance >= 0)) {
    return fail("resample_tolerance must be finite and >= 0");
  }
  std::string sub;
  if (!pose_bounds.IsValid(&sub)) return fail("pose_bounds: " + sub);
  if (!shape_prior.IsValid(&sub)) return fail("shape_prior: " + sub);
  if (!contour.IsValid(&sub)) return fail("contour: " + sub);
  return true;
}

// ---------------------------------------------------------------------------

struct ShapeObjective::Impl {
  std::span<const AdaptationFrame> frames;
  ShapeObjectiveOptions options;
  int num_views = 0;
  bool has_texture = false;
  std::vector<std::vector<DistanceMap>> maps;  // per frame, per view (shallow copies)

  // The frozen linearisation.
  std::shared_ptr<const ContourModel> model;
  Vector63 model_shape = Vector63::Zero();
  double model_spacing = 0;
  std::vector<std::unique_ptr<ContourObjective>> objectives;  // per frame
  std::vector<std::unique_ptr<sq::Raycaster::Scene>> scenes;  // per frame (E_t visibility)
  std::vector<RimSet> rims;                                   // per frame
  struct TextureVertex {
    std::int16_t part = 0;
    std::int32_t index = 0;
    int obs_begin = 0, obs_end = 0;  // into observations
  };
  struct Observation {
    int frame = 0;
    int view = 0;
  };
  std::vector<TextureVertex> texture_vertices;
  std::vector<Observation> observations;

  void Unpack(const Eigen::VectorXd& q, const char* where, sq::BodyShape* shape,
              std::vector<sq::FullBodyPose>* poses) const {
    const int expected = ShapeAdaptationDim(static_cast<int>(frames.size()));
    if (q.size() != expected) {
      throw std::invalid_argument(std::string(where) + ": q has size " + std::to_string(q.size()) +
                                  ", expected " + std::to_string(expected));
    }
    Vector63 s;
    UnpackShapeAndPoses(q, &s, poses);
    *shape = sq::BodyShape::FromVector(s);
    std::string why;
    if (!shape->IsValid(&why)) throw std::invalid_argument(std::string(where) + ": shape: " + why);
    for (std::size_t i = 0; i < poses->size(); ++i) {
      if (!(*poses)[i].IsFinite()) {
        throw std::invalid_argument(std::string(where) + ": pose of frame " + std::to_string(i) +
                                    " is not finite");
      }
    }
  }

  void Linearize(const Eigen::VectorXd& q, std::mt19937* rng, double fraction, bool force_resample);
  double Evaluate(const Eigen::VectorXd& q, Eigen::VectorXd* gradient, ShapeObjectiveTerms* terms,
                  GradientBlocks blocks) const;
};

void ShapeObjective::Impl::Linearize(const Eigen::VectorXd& q, std::mt19937* rng, double fraction,
                                     bool force_resample) {
  if (!(fraction > 0 && fraction <= 1)) {
    throw std::invalid_argument("ShapeObjective::Linearize: fraction must be in (0, 1]");
  }
  sq::BodyShape shape;
  std::vector<sq::FullBodyPose> poses;
  Unpack(q, "ShapeObjective::Linearize", &shape, &poses);
  const Vector63 s = shape.AsVector();
  const bool resample =
      force_resample || model == nullptr || model_spacing != options.vertex_spacing ||
      (options.resample_tolerance == 0
           ? s != model_shape
           : (s - model_shape).cwiseAbs().maxCoeff() > options.resample_tolerance);
  const int num_frames = static_cast<int>(frames.size());
  if (resample) {
    ContourModelOptions mo = options.contour;
    mo.vertex_spacing = options.vertex_spacing;
    mo.full_body = true;
    model = std::make_shared<const ContourModel>(shape, mo);
    model_shape = s;
    model_spacing = options.vertex_spacing;
    objectives.clear();
    scenes.clear();
    for (int i = 0; i < num_frames; ++i) {
      objectives.push_back(std::make_unique<ContourObjective>(model));
      if (has_texture) scenes.push_back(model->raycaster().NewScene());
    }
  }
  // Per-frame generators drawn from the caller's, so that the result does
  // not depend on the scheduling.
  std::vector<std::mt19937> frame_rngs;
  if (rng != nullptr) {
    for (int i = 0; i < num_frames; ++i) frame_rngs.emplace_back((*rng)());
  }
  const bool subsample = rng != nullptr && fraction < 1;
  rims.assign(num_frames, RimSet{});
  tbb::parallel_for(0, num_frames, [&](int i) {
    rims[i] = objectives[i]->FindRim(poses[i], maps[i], rng != nullptr ? &frame_rngs[i] : nullptr,
                                     subsample ? fraction : 1.0);
  });

  texture_vertices.clear();
  observations.clear();
  if (!has_texture || options.texture_weight == 0) return;
  // The texture vertices: a random subset of all vertices of the 15 parts.
  std::vector<TextureVertex> all;
  for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
    const int n = model->Vertices(sq::TypeOf(static_cast<sq::Part>(p))).sampling.NumVertices();
    for (int k = 0; k < n; ++k) all.push_back({static_cast<std::int16_t>(p), k, 0, 0});
  }
  if (subsample && !all.empty()) {
    const std::size_t keep =
        std::min(all.size(),
                 static_cast<std::size_t>(std::ceil(fraction * static_cast<double>(all.size()))));
    for (std::size_t k = 0; k < keep; ++k) {
      std::uniform_int_distribution<std::size_t> pick(k, all.size() - 1);
      std::swap(all[k], all[pick(*rng)]);
    }
    all.resize(keep);
  }
  // seen[i][k]: bit c set if view c of frame i sees vertex all[k]
  // (facing the camera by at least texture_min_cos, inside the colour grid, unoccluded).
  const double tolerance = model->options().visibility_tolerance;
  std::vector<std::vector<std::uint32_t>> seen(num_frames,
                                               std::vector<std::uint32_t>(all.size(), 0));
  tbb::parallel_for(0, num_frames, [&](int i) {
    const sq::PosedBody body = sq::PoseBody(model->shape(), poses[i]);
    scenes[i]->SetPose(body);
    std::vector<Eigen::Vector3d> points;
    std::vector<std::size_t> which;
    for (int c = 0; c < num_views; ++c) {
      const cv::Mat3f& colour = frames[i].views[c].colour;
      if (colour.empty()) continue;
      const sq::Camera& camera = *maps[i][c].camera;
      points.clear();
      which.clear();
      for (std::size_t k = 0; k < all.size(); ++k) {
        const int p = all[k].part;
        const PartVertices& pv = model->Vertices(sq::TypeOf(static_cast<sq::Part>(p)));
        const Eigen::Vector3d X = body.world_from_primitive[p] * pv.points[all[k].index];
        const Eigen::Vector3d n = body.world_from_primitive[p].linear() * pv.normals[all[k].index];
        const Eigen::Vector3d to_camera = camera.center() - X;
        if (!(n.dot(to_camera) > options.texture_min_cos * to_camera.norm())) continue;
        Eigen::Vector2d pixel;
        if (!camera.Project(X, &pixel) || !InsideGrid(colour, maps[i][c], pixel)) continue;
        points.push_back(X);
        which.push_back(k);
      }
      const std::vector<std::uint8_t> visible = scenes[i]->Visible(camera, points, tolerance);
      for (std::size_t j = 0; j < which.size(); ++j) {
        if (visible[j]) seen[i][which[j]] |= (1u << c);
      }
    }
  });
  for (std::size_t k = 0; k < all.size(); ++k) {
    TextureVertex tv = all[k];
    tv.obs_begin = static_cast<int>(observations.size());
    for (int i = 0; i < num_frames; ++i) {
      for (int c = 0; c < num_views; ++c) {
        if (seen[i][k] & (1u << c)) observations.push_back({i, c});
      }
    }
    tv.obs_end = static_cast<int>(observations.size());
    if (tv.obs_end > tv.obs_begin) texture_vertices.push_back(tv);
  }
}

double ShapeObjective::Impl::Evaluate(const Eigen::VectorXd& q, Eigen::VectorXd* gradient,
                                      ShapeObjectiveTerms* terms, GradientBlocks blocks) const {
  if (model == nullptr) throw std::logic_error("ShapeObjective::Evaluate: call Linearize() first");
  sq::BodyShape shape;
  std::vector<sq::FullBodyPose> poses;
  Unpack(q, "ShapeObjective::Evaluate", &shape, &poses);
  const int num_frames = static_cast<int>(frames.size());
  const bool want_gradient = gradient != nullptr;
  const bool want_shape = want_gradient && blocks != GradientBlocks::kPosesOnly;
  const bool want_poses = want_gradient && blocks != GradientBlocks::kShapeOnly;
  // At the sampled shape the frozen vertices are the model's own points.
  const bool at_sampled_shape = shape.AsVector() == model_shape;
  auto primitive_point = [&](int part, int index, const sq::SuperquadricParams& s,
                             const Eigen::Vector2d& uv) -> Eigen::Vector3d {
    if (at_sampled_shape)
      return model->Vertices(sq::TypeOf(static_cast<sq::Part>(part))).points[index];
    return sq::SurfacePoint(s, uv[0], uv[1]);
  };

  std::vector<sq::PosedBody> bodies(num_frames);
  std::vector<FrameAccumulator> acc(num_frames);
  std::vector<double> frame_contour(num_frames, 0.0), frame_outline(num_frames, 0.0);
  const double inv_pairs = 1.0 / (static_cast<double>(num_frames) * std::max(1, num_views));

  // E_s (S2) and its d/dX, per frame.
  tbb::parallel_for(0, num_frames, [&](int i) {
    bodies[i] = sq::PoseBody(shape, poses[i]);
    const sq::PosedBody& body = bodies[i];
    acc[i].Reset(want_shape);
    double sum_views = 0;
    for (int c = 0; c < num_views; ++c) {
      const DistanceMap& view = maps[i][c];
      const sq::Camera& camera = *view.camera;
      const std::vector<RimVertex>& rim = rims[i].per_view[c];
      if (rim.empty()) {
        sum_views += view.truncation;
        if (options.outline_weight > 0 && !frames[i].views[c].outline.empty()) frame_outline[i] += view.truncation;
        continue;
      }
      const double inv_n = 1.0 / static_cast<double>(rim.size());
      double sum = 0;
      // Per rim vertex: its point, its DT index and d E / d pixel of the
      // terms that see it (E_s, and E_o below), for one Jacobian pass.
      struct RimPoint {
        const sq::SuperquadricParams* params = nullptr;
        const Eigen::Vector2d* uv = nullptr;
        Eigen::Vector3d X;
        Eigen::Vector2d index;
        Eigen::Vector2d d_e_d_pixel = Eigen::Vector2d::Zero();
        bool projected = false;
      };
      std::vector<RimPoint> points(rim.size());
      for (std::size_t k = 0; k < rim.size(); ++k) {
        const RimVertex& rv = rim[k];
        RimPoint& rp = points[k];
        rp.params = &shape.OfPart(static_cast<sq::Part>(rv.part));
        rp.uv = &model->Vertices(sq::TypeOf(static_cast<sq::Part>(rv.part))).sampling.uv[rv.index];
        rp.X = body.world_from_primitive[rv.part] * primitive_point(rv.part, rv.index, *rp.params, *rp.uv);
        Eigen::Vector2d pixel;
        if (!camera.Project(rp.X, &pixel)) {
          sum += view.truncation;
          continue;
        }
        rp.projected = true;
        rp.index = view.ToIndex(pixel);
        Eigen::Vector2d d_dt_d_pixel;
        sum += view.Lookup(pixel, want_gradient ? &d_dt_d_pixel : nullptr);
        if (want_gradient) rp.d_e_d_pixel = inv_n * d_dt_d_pixel;
      }
      sum_views += sum * inv_n;
      // E_o: each outline point's distance to the nearest projected rim
      // vertex (DT pixels, truncated), averaged over the outline points.
      const std::vector<Eigen::Vector2f>& outline = frames[i].views[c].outline;
      if (options.outline_weight > 0 && !outline.empty()) {
        const double tau = view.truncation;
        const double inv_o = 1.0 / static_cast<double>(outline.size());
        double sum_o = 0;
        for (const Eigen::Vector2f& o : outline) {
          const Eigen::Vector2d od = o.cast<double>();
          double best = tau * tau;
          int nearest = -1;
          for (std::size_t k = 0; k < points.size(); ++k) {
            if (!points[k].projected) continue;
            const double d2 = (points[k].index - od).squaredNorm();
            if (d2 < best) {
              best = d2;
              nearest = static_cast<int>(k);
            }
          }
          if (nearest < 0) {
            sum_o += tau;
            continue;
          }
          const double d = std::sqrt(best);
          sum_o += d;
          if (want_gradient && d > 0) {
            // d index / d pixel = scale.
            points[nearest].d_e_d_pixel +=
                (options.outline_weight * inv_o * view.scale / d) * (points[nearest].index - od);
          }
        }
        frame_outline[i] += sum_o * inv_o;
      }
      if (!want_gradient) continue;
      // (S4)/(S5): J_c J_P, then the vertex Jacobians via the accumulator.
      for (std::size_t k = 0; k < rim.size(); ++k) {
        const RimPoint& rp = points[k];
        if (!rp.projected || rp.d_e_d_pixel.isZero(0)) continue;
        const Eigen::Vector3d d_e_d_x =
            inv_pairs * (camera.ProjectionJacobian(rp.X).transpose() * rp.d_e_d_pixel);
        acc[i].Add(body, rim[k].part, *rp.params, *rp.uv, rp.X, d_e_d_x);
      }
    }
    frame_contour[i] = sum_views;
  });
  double contour = 0, outline = 0;
  for (double v : frame_contour) contour += v;
  for (double v : frame_outline) outline += v;
  contour *= inv_pairs;
  outline *= inv_pairs;

  // E_t (S7) and (S8); it couples the frames, so it runs over the vertices,
  // in fixed chunks (each with its own accumulators, merged in order: the
  // result does not depend on the scheduling).
  double texture = 0;
  const double lambda = options.texture_weight;
  if (!texture_vertices.empty()) {
    const double inv_v = 1.0 / static_cast<double>(texture_vertices.size());
    const int num_vertices = static_cast<int>(texture_vertices.size());
    const int num_chunks = std::min(8, num_vertices);
    std::vector<double> chunk_texture(num_chunks, 0.0);
    std::vector<std::vector<FrameAccumulator>> chunk_acc(want_gradient ? num_chunks : 0);
    tbb::parallel_for(0, num_chunks, [&](int chunk) {
      std::vector<FrameAccumulator>* cacc = want_gradient ? &chunk_acc[chunk] : nullptr;
      if (cacc != nullptr) {
        cacc->resize(num_frames);
        for (FrameAccumulator& a : *cacc) a.Reset(want_shape);
      }
      std::vector<Eigen::Vector3d> t, X;
      std::vector<Eigen::Matrix<double, 2, 3>> dt;
      double sum = 0;
      const int begin =
          static_cast<int>(static_cast<std::int64_t>(num_vertices) * chunk / num_chunks);
      const int end =
          static_cast<int>(static_cast<std::int64_t>(num_vertices) * (chunk + 1) / num_chunks);
      for (int k = begin; k < end; ++k) {
        const TextureVertex& tv = texture_vertices[k];
        const int n = tv.obs_end - tv.obs_begin;
        const sq::SuperquadricParams& s = shape.OfPart(static_cast<sq::Part>(tv.part));
        const Eigen::Vector2d& uv =
            model->Vertices(sq::TypeOf(static_cast<sq::Part>(tv.part))).sampling.uv[tv.index];
        const Eigen::Vector3d zeta = primitive_point(tv.part, tv.index, s, uv);
        t.resize(n);
        X.resize(n);
        dt.resize(n);
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (int j = 0; j < n; ++j) {
          const Observation& o = observations[tv.obs_begin + j];
          X[j] = bodies[o.frame].world_from_primitive[tv.part] * zeta;
          const DistanceMap& grid = maps[o.frame][o.view];
          Eigen::Vector2d pixel;
          if (!grid.camera->Project(X[j], &pixel)) pixel.setConstant(std::nan(""));
          t[j] = LookupColour(frames[o.frame].views[o.view].colour, grid, pixel, &dt[j]);
          if (!pixel.allFinite()) dt[j].setZero();
          mean += t[j];
        }
        mean /= n;
        double var = 0;
        for (int j = 0; j < n; ++j) var += (t[j] - mean).squaredNorm();
        sum += var / n;
        if (cacc == nullptr) continue;
        for (int j = 0; j < n; ++j) {
          const Observation& o = observations[tv.obs_begin + j];
          // (S8); the mean's own derivative cancels (sum_j (t_j - mean) = 0).
          const Eigen::Vector2d d_e_d_pixel = dt[j] * ((2.0 / n) * (t[j] - mean));
          if (d_e_d_pixel.isZero(0)) continue;
          const Eigen::Vector3d d_e_d_x =
              (lambda * inv_v) *
              (maps[o.frame][o.view].camera->ProjectionJacobian(X[j]).transpose() * d_e_d_pixel);
          (*cacc)[o.frame].Add(bodies[o.frame], tv.part, s, uv, X[j], d_e_d_x);
        }
      }
      chunk_texture[chunk] = sum;
    });
    for (int chunk = 0; chunk < num_chunks; ++chunk) {
      texture += chunk_texture[chunk];
      if (!want_gradient) continue;
      for (int i = 0; i < num_frames; ++i) acc[i].Merge(chunk_acc[chunk][i]);
    }
    texture *= inv_v;
  }

  // E_p (S9)
  const double mu = options.penalty_weight;
  double pose_penalty = 0;
  std::vector<Vector25> pose_penalty_gradient(num_frames, Vector25::Zero());
  for (int i = 0; i < num_frames; ++i) {
    pose_penalty += PosePenalty(options.pose_bounds, poses[i],
                                want_gradient ? &pose_penalty_gradient[i] : nullptr);
  }
  Vector63 shape_penalty_gradient = Vector63::Zero();
  const double shape_penalty = ShapePenalty(options.shape_prior, shape.AsVector(),
                                            want_gradient ? &shape_penalty_gradient : nullptr);

  const double total =
      contour + options.outline_weight * outline + lambda * texture + mu * (pose_penalty + shape_penalty);
  if (terms != nullptr) {
    terms->contour = contour;
    terms->outline = outline;
    terms->texture = texture;
    terms->pose_penalty = pose_penalty;
    terms->shape_penalty = shape_penalty;
    terms->total = total;
    terms->rim_vertices = 0;
    for (const RimSet& r : rims) terms->rim_vertices += r.Total();
    terms->texture_vertices = static_cast<int>(texture_vertices.size());
  }
  if (!want_gradient) return total;

  // The chain Jacobians, once per (frame, part).
  std::vector<Vector63> frame_shape_gradient(num_frames, Vector63::Zero());
  gradient->setZero(q.size());
  tbb::parallel_for(0, num_frames, [&](int i) {
    const sq::PosedBody& body = bodies[i];
    const FrameAccumulator& a = acc[i];
    Vector25 g_pose = Vector25::Zero();
    Vector63 g_shape = Vector63::Zero();
    PoseJacobian J0;
    ShapeJacobian J_centre;
    for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
      if (!a.touched[p]) continue;
      const sq::Part part = static_cast<sq::Part>(p);
      if (want_poses) {
        sq::PointJacobianWrtPose(body, part, body.world_from_primitive[p].translation(), &J0);
        g_pose += J0.transpose() * a.g[p];
        const auto& chain = model->ChainDofs(part);
        for (int d = 3; d < kPoseDim; ++d) {
          if (chain.test(d)) g_pose[d] += body.dof_axis[d].dot(a.m[p]);
        }
      }
      if (want_shape) {
        sq::PrimitiveCentreJacobianWrtShape(shape, body, part, &J_centre);
        g_shape += J_centre.transpose() * a.g[p];
      }
    }
    if (want_shape) {
      for (int type = 0; type < sq::kNumPartTypes; ++type) {
        g_shape.segment<kP>(kP * type) += a.primitive.col(type);
      }
      frame_shape_gradient[i] = g_shape;
    }
    if (want_poses) {
      gradient->segment<kPoseDim>(kShapeDim + kPoseDim * i) =
          g_pose + mu * pose_penalty_gradient[i];
    }
  });
  if (want_shape) {
    Vector63 g_shape = mu * shape_penalty_gradient;
    for (const Vector63& g : frame_shape_gradient) g_shape += g;
    gradient->head<kShapeDim>() = g_shape;
  }
  return total;
}

// ---------------------------------------------------------------------------

ShapeObjective::ShapeObjective(std::span<const AdaptationFrame> frames,
                               const ShapeObjectiveOptions& options)
    : impl_(std::make_unique<Impl>()) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("ShapeObjective: options: " + why);
  if (frames.empty()) throw std::invalid_argument("ShapeObjective: no frames");
  Impl& m = *impl_;
  m.frames = frames;
  m.options = options;
  m.num_views = static_cast<int>(frames[0].views.size());
  if (m.num_views > 32) throw std::invalid_argument("ShapeObjective: more than 32 views per frame");
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const AdaptationFrame& f = frames[i];
    const std::string name = "ShapeObjective: frames[" + std::to_string(i) + "]";
    if (static_cast<int>(f.views.size()) != m.num_views) {
      throw std::invalid_argument(name + " has " + std::to_string(f.views.size()) +
                                  " views, expected " + std::to_string(m.num_views) +
                                  " (as frames[0])");
    }
    if (!f.pose.IsFinite()) throw std::invalid_argument(name + ": pose is not finite");
    std::vector<DistanceMap> maps;
    for (std::size_t c = 0; c < f.views.size(); ++c) {
      const AdaptationView& v = f.views[c];
      if (!v.distance.IsValid(&why)) {
        throw std::invalid_argument(name + ".views[" + std::to_string(c) + "].distance: " + why);
      }
      if (!v.colour.empty()) {
        if (v.colour.type() != CV_32FC3) {
          throw std::invalid_argument(name + ".views[" + std::to_string(c) +
                                      "].colour must be CV_32FC3");
        }
        m.has_texture = true;
      }
      maps.push_back(v.distance);
    }
    m.maps.push_back(std::move(maps));
  }
}

ShapeObjective::~ShapeObjective() = default;
ShapeObjective::ShapeObjective(ShapeObjective&&) noexcept = default;
ShapeObjective& ShapeObjective::operator=(ShapeObjective&&) noexcept = default;

int ShapeObjective::num_frames() const { return static_cast<int>(impl_->frames.size()); }
int ShapeObjective::num_views() const { return impl_->num_views; }
const ShapeObjectiveOptions& ShapeObjective::options() const { return impl_->options; }
bool ShapeObjective::has_texture() const { return impl_->has_texture; }

void ShapeObjective::set_vertex_spacing(double spacing) {
  if (!(std::isfinite(spacing) && spacing > 0)) {
    throw std::invalid_argument("ShapeObjective::set_vertex_spacing: spacing must be > 0");
  }
  impl_->options.vertex_spacing = spacing;
}

Eigen::VectorXd ShapeObjective::InitialParameters(const sq::BodyShape& shape) const {
  std::vector<sq::FullBodyPose> poses;
  for (const AdaptationFrame& f : impl_->frames) poses.push_back(f.pose);
  return PackShapeAndPoses(shape, poses);
}

void ShapeObjective::Linearize(const Eigen::VectorXd& q, std::mt19937* rng, double fraction) {
  impl_->Linearize(q, rng, fraction, /*force_resample=*/false);
}

bool ShapeObjective::IsLinearized() const { return impl_->model != nullptr; }

const sq::BodyShape& ShapeObjective::SampledShape() const {
  if (impl_->model == nullptr)
    throw std::logic_error("ShapeObjective::SampledShape: not linearised");
  return impl_->model->shape();
}

double ShapeObjective::Evaluate(const Eigen::VectorXd& q, Eigen::VectorXd* gradient,
                                ShapeObjectiveTerms* terms, GradientBlocks blocks) const {
  return impl_->Evaluate(q, gradient, terms, blocks);
}

double ShapeObjective::EvaluateFull(const Eigen::VectorXd& q, ShapeObjectiveTerms* terms) {
  impl_->Linearize(q, nullptr, 1.0, /*force_resample=*/true);
  return Evaluate(q, nullptr, terms, GradientBlocks::kAll);
}

}  // namespace mvpose::adapt
