#include "mvpose/adapt/contour_objective.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

namespace mvpose::adapt {
namespace {

using Gradient25 = Eigen::Matrix<double, sq::kFullBodyPoseDim, 1>;
using PoseJacobian = Eigen::Matrix<double, 3, sq::kFullBodyPoseDim>;

void CheckViews(std::span<const DistanceMap> views, const char* where) {
  for (std::size_t c = 0; c < views.size(); ++c) {
    std::string why;
    if (!views[c].IsValid(&why)) {
      throw std::invalid_argument(std::string(where) + ": views[" + std::to_string(c) + "]: " + why);
    }
  }
}

}  // namespace

// ---------------------------------------------------------------------------
// DistanceMap

Eigen::Vector2d DistanceMap::ToIndex(const Eigen::Vector2d& pixel) const {
  return {scale * pixel.x() - offset.x, scale * pixel.y() - offset.y};
}

double DistanceMap::Lookup(const Eigen::Vector2d& pixel, Eigen::Vector2d* gradient) const {
  if (gradient != nullptr) gradient->setZero();
  const double trunc = truncation;
  const Eigen::Vector2d idx = ToIndex(pixel);
  // Beyond one cell outside the region every corner is outside: the value
  // is the truncation (this also keeps huge coordinates away from the int
  // conversion below).
  if (!(idx.x() > -1.0 && idx.y() > -1.0 && idx.x() < dt.cols && idx.y() < dt.rows)) return trunc;
  const double fx_floor = std::floor(idx.x());
  const double fy_floor = std::floor(idx.y());
  const int ix = static_cast<int>(fx_floor);
  const int iy = static_cast<int>(fy_floor);
  const double fx = idx.x() - fx_floor;
  const double fy = idx.y() - fy_floor;
  auto T = [&](int x, int y) -> double {
    if (x < 0 || y < 0 || x >= dt.cols || y >= dt.rows) return trunc;
    return std::min(static_cast<double>(dt(y, x)), trunc);
  };
  const double t00 = T(ix, iy);
  const double t10 = T(ix + 1, iy);
  const double t01 = T(ix, iy + 1);
  const double t11 = T(ix + 1, iy + 1);
  // method/adapt.md (S3)
  const double value = (1 - fx) * (1 - fy) * t00 + fx * (1 - fy) * t10 + (1 - fx) * fy * t01 +
                       fx * fy * t11;
  if (gradient != nullptr) {
    // (S6), with respect to the DT index; the index is scale * pixel.
    const double d_fx = (t00 - t10) * (fy - 1) - (t01 - t11) * fy;
    const double d_fy = (t00 - t01) * (fx - 1) - (t10 - t11) * fx;
    *gradient = Eigen::Vector2d(scale * d_fx, scale * d_fy);
  }
  return value;
}

bool DistanceMap::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (camera == nullptr) return fail("camera is null");
  if (!(std::isfinite(scale) && scale > 0)) return fail("scale must be finite and > 0");
  if (!(std::isfinite(truncation) && truncation >= 0)) return fail("truncation must be finite and >= 0");
  return true;
}

DistanceMap MakeDistanceMap(const sq::Camera* camera, const cv::Mat& edge_mask, cv::Point offset,
                            double scale, float truncation) {
  if (edge_mask.empty() || edge_mask.type() != CV_8UC1) {
    throw std::invalid_argument("MakeDistanceMap: edge_mask must be a non-empty CV_8UC1 image");
  }
  DistanceMap map;
  map.camera = camera;
  map.offset = offset;
  map.scale = scale;
  map.truncation = truncation;
  std::string why;
  if (!map.IsValid(&why)) throw std::invalid_argument("MakeDistanceMap: " + why);
  if (cv::countNonZero(edge_mask) == 0) {
    map.dt = cv::Mat1f(edge_mask.size(), truncation);
    return map;
  }
  cv::Mat1b non_edge = (edge_mask == 0);
  cv::Mat dist;
  cv::distanceTransform(non_edge, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
  map.dt = dist;
  return map;
}

// ---------------------------------------------------------------------------
// ContourModel

bool ContourModelOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  if (!(std::isfinite(vertex_spacing) && vertex_spacing > 0)) return fail("vertex_spacing must be > 0");
  if (!(std::isfinite(visibility_tolerance) && visibility_tolerance >= 0)) {
    return fail("visibility_tolerance must be finite and >= 0");
  }
  if (!(std::isfinite(raycaster_mesh_spacing) && raycaster_mesh_spacing > 0)) {
    return fail("raycaster_mesh_spacing must be > 0");
  }
  return true;
}

namespace {
std::shared_ptr<const sq::Raycaster> BuildRaycaster(const sq::BodyShape& shape,
                                                    const ContourModelOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("ContourModel: options: " + why);
  if (!shape.IsValid(&why)) throw std::invalid_argument("ContourModel: shape: " + why);
  sq::RaycasterOptions ro;
  ro.mesh_spacing = options.raycaster_mesh_spacing;
  return std::make_shared<const sq::Raycaster>(shape, ro);
}
}  // namespace

ContourModel::ContourModel(const sq::BodyShape& shape, const ContourModelOptions& options)
    : options_(options), raycaster_(BuildRaycaster(shape, options)) {
  Init();
}

ContourModel::ContourModel(std::shared_ptr<const sq::Raycaster> raycaster,
                           const ContourModelOptions& options)
    : options_(options), raycaster_(std::move(raycaster)) {
  if (raycaster_ == nullptr) throw std::invalid_argument("ContourModel: raycaster is null");
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("ContourModel: options: " + why);
  Init();
}

void ContourModel::Init() {
  num_parts_ = options_.full_body ? sq::kNumFullBodyParts : sq::kNumUpperBodyParts;
  const sq::BodyShape& body_shape = shape();
  for (int t = 0; t < sq::kNumPartTypes; ++t) {
    const sq::SuperquadricParams& s = body_shape.parts[t];
    PartVertices& pv = vertices_[t];
    // method/superquadric.md (Q12)
    pv.sampling = sq::SampleEqualDistance(s, options_.vertex_spacing);
    pv.neighbours = pv.sampling.NeighbourPairs();
    const int n = pv.sampling.NumVertices();
    pv.points.resize(n);
    pv.normals.resize(n);
    pv.normal_dot_point.resize(n);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d& uv = pv.sampling.uv[i];
      pv.points[i] = sq::SurfacePoint(s, uv[0], uv[1]);
      pv.normals[i] = sq::SurfaceNormal(s, uv[0], uv[1]);
      pv.normal_dot_point[i] = pv.normals[i].dot(pv.points[i]);
    }
  }
  // The rotational DOFs on each part's chain, read off the kinematics: the
  // column of d X / d pose for DOF d is axis_d x (X - pivot_d), so it
  // changes with X exactly for the DOFs that move the part.
  const sq::PosedBody body = sq::PoseBody(body_shape, sq::FullBodyPose::Canonical());
  for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
    const sq::Part part = static_cast<sq::Part>(p);
    const Eigen::Vector3d x0 = body.world_from_primitive[p].translation();
    PoseJacobian J0, J1, J2;
    sq::PointJacobianWrtPose(body, part, x0, &J0);
    sq::PointJacobianWrtPose(body, part, x0 + Eigen::Vector3d::UnitX(), &J1);
    sq::PointJacobianWrtPose(body, part, x0 + Eigen::Vector3d::UnitY(), &J2);
    chain_dofs_[p].reset();
    for (int d = 3; d < sq::kFullBodyPoseDim; ++d) {
      if ((J1.col(d) - J0.col(d)).norm() > 0 || (J2.col(d) - J0.col(d)).norm() > 0) {
        chain_dofs_[p].set(d);
      }
    }
  }
}

int ContourModel::NumVertices() const {
  int n = 0;
  for (int p = 0; p < num_parts_; ++p) n += Vertices(sq::TypeOf(static_cast<sq::Part>(p))).sampling.NumVertices();
  return n;
}

int RimSet::Total() const {
  int n = 0;
  for (const auto& v : per_view) n += static_cast<int>(v.size());
  return n;
}

// ---------------------------------------------------------------------------
// ContourObjective

ContourObjective::ContourObjective(std::shared_ptr<const ContourModel> model) : model_(std::move(model)) {
  if (model_ == nullptr) throw std::invalid_argument("ContourObjective: model is null");
  scene_ = model_->raycaster().NewScene();
}

ContourObjective::~ContourObjective() = default;
ContourObjective::ContourObjective(ContourObjective&&) noexcept = default;
ContourObjective& ContourObjective::operator=(ContourObjective&&) noexcept = default;

RimSet ContourObjective::FindRim(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views,
                                 std::mt19937* rng, double fraction) {
  if (!pose.IsFinite()) throw std::invalid_argument("ContourObjective::FindRim: pose is not finite");
  return FindRimOnBody(sq::PoseBody(model_->shape(), pose), views, rng, fraction);
}

RimSet ContourObjective::FindRim(const sq::FullBodyPose& pose, std::span<const DistanceMap> views,
                                 std::mt19937* rng, double fraction) {
  if (!model_->options().full_body) {
    throw std::invalid_argument(
        "ContourObjective::FindRim: a full-body pose needs a ContourModel with full_body = true");
  }
  if (!pose.IsFinite()) throw std::invalid_argument("ContourObjective::FindRim: pose is not finite");
  return FindRimOnBody(sq::PoseBody(model_->shape(), pose), views, rng, fraction);
}

RimSet ContourObjective::FindRimOnBody(const sq::PosedBody& body, std::span<const DistanceMap> views,
                                       std::mt19937* rng, double fraction) {
  CheckViews(views, "ContourObjective::FindRim");
  if (!(fraction > 0 && fraction <= 1)) {
    throw std::invalid_argument("ContourObjective::FindRim: fraction must be in (0, 1]");
  }
  scene_->SetPose(body);
  const int num_parts = std::min(body.num_parts, model_->num_parts());
  RimSet rim;
  rim.per_view.resize(views.size());
  std::vector<double> g;
  std::vector<std::uint8_t> flag;
  std::vector<Eigen::Vector3d> world;
  for (std::size_t c = 0; c < views.size(); ++c) {
    const sq::Camera& camera = *views[c].camera;
    std::vector<RimVertex> candidates;
    for (int p = 0; p < num_parts; ++p) {
      const PartVertices& pv = model_->Vertices(sq::TypeOf(static_cast<sq::Part>(p)));
      const Eigen::Isometry3d& world_from_primitive = body.world_from_primitive[p];
      // (Q13) g_v = n_v . (X_v - C), evaluated in the primitive frame (the
      // transform is rigid).
      const Eigen::Vector3d centre_in_primitive = world_from_primitive.inverse() * camera.center();
      const int n = static_cast<int>(pv.points.size());
      g.resize(n);
      for (int i = 0; i < n; ++i) g[i] = pv.normal_dot_point[i] - pv.normals[i].dot(centre_in_primitive);
      flag.assign(n, 0);
      const bool front_facing = model_->options().rim_choice == RimChoice::kFrontFacing;
      for (const auto& [i, j] : pv.neighbours) {
        if ((g[i] < 0) == (g[j] < 0)) continue;
        if (front_facing) {
          flag[g[i] < 0 ? i : j] = 1;
        } else {
          flag[std::abs(g[i]) <= std::abs(g[j]) ? i : j] = 1;
        }
      }
      for (int i = 0; i < n; ++i) {
        if (flag[i]) candidates.push_back({static_cast<std::int16_t>(p), i});
      }
    }
    if (rng != nullptr && fraction < 1 && !candidates.empty()) {
      const std::size_t keep = std::min(
          candidates.size(),
          static_cast<std::size_t>(std::ceil(fraction * static_cast<double>(candidates.size()))));
      // Partial Fisher-Yates: the first `keep` entries are a uniform subset.
      for (std::size_t k = 0; k < keep; ++k) {
        std::uniform_int_distribution<std::size_t> pick(k, candidates.size() - 1);
        std::swap(candidates[k], candidates[pick(*rng)]);
      }
      candidates.resize(keep);
    }
    world.resize(candidates.size());
    for (std::size_t k = 0; k < candidates.size(); ++k) {
      const RimVertex& rv = candidates[k];
      const PartVertices& pv = model_->Vertices(sq::TypeOf(static_cast<sq::Part>(rv.part)));
      world[k] = body.world_from_primitive[rv.part] * pv.points[rv.index];
    }
    const std::vector<std::uint8_t> visible =
        scene_->Visible(camera, world, model_->options().visibility_tolerance);
    std::vector<RimVertex>& out = rim.per_view[c];
    out.reserve(candidates.size());
    for (std::size_t k = 0; k < candidates.size(); ++k) {
      if (visible[k]) out.push_back(candidates[k]);
    }
  }
  return rim;
}

double ContourObjective::EvaluateOnBody(const sq::PosedBody& body, std::span<const DistanceMap> views,
                                        const RimSet& rim, Gradient25* gradient) const {
  CheckViews(views, "ContourObjective::Evaluate");
  if (rim.per_view.size() != views.size()) {
    throw std::invalid_argument("ContourObjective::Evaluate: rim has " +
                                std::to_string(rim.per_view.size()) + " views, expected " +
                                std::to_string(views.size()));
  }
  const int num_parts = std::min(body.num_parts, model_->num_parts());
  if (gradient != nullptr) gradient->setZero();
  if (views.empty()) return 0;

  std::array<Eigen::Vector3d, sq::kNumFullBodyParts> sum_g;   // sum of dDT/dX
  std::array<Eigen::Vector3d, sq::kNumFullBodyParts> sum_m;   // sum of (X - X0) x dDT/dX
  std::array<bool, sq::kNumFullBodyParts> touched;
  double total = 0;
  for (std::size_t c = 0; c < views.size(); ++c) {
    const DistanceMap& view = views[c];
    const sq::Camera& camera = *view.camera;
    const std::vector<RimVertex>& vertices = rim.per_view[c];
    if (vertices.empty()) {
      total += view.truncation;
      continue;
    }
    touched.fill(false);
    double sum = 0;
    for (const RimVertex& rv : vertices) {
      if (rv.part < 0 || rv.part >= num_parts) {
        throw std::invalid_argument("ContourObjective::Evaluate: rim vertex of part " +
                                    std::to_string(rv.part) + " outside the model's " +
                                    std::to_string(num_parts) + " parts");
      }
      const PartVertices& pv = model_->Vertices(sq::TypeOf(static_cast<sq::Part>(rv.part)));
      if (rv.index < 0 || rv.index >= static_cast<int>(pv.points.size())) {
        throw std::invalid_argument("ContourObjective::Evaluate: rim vertex index out of range");
      }
      const Eigen::Isometry3d& world_from_primitive = body.world_from_primitive[rv.part];
      const Eigen::Vector3d X = world_from_primitive * pv.points[rv.index];
      Eigen::Vector2d pixel;
      if (!camera.Project(X, &pixel)) {
        sum += view.truncation;
        continue;
      }
      Eigen::Vector2d d_dt_d_pixel;
      sum += view.Lookup(pixel, gradient != nullptr ? &d_dt_d_pixel : nullptr);
      if (gradient == nullptr || d_dt_d_pixel.isZero(0)) continue;
      // dDT/dX = dDT/dpixel * J_pixel_wrt_point ((Q16) with distortion).
      const Eigen::Vector3d d_dt_d_point = camera.ProjectionJacobian(X).transpose() * d_dt_d_pixel;
      if (!touched[rv.part]) {
        touched[rv.part] = true;
        sum_g[rv.part].setZero();
        sum_m[rv.part].setZero();
      }
      sum_g[rv.part] += d_dt_d_point;
      sum_m[rv.part] += (X - world_from_primitive.translation()).cross(d_dt_d_point);
    }
    const double inv_n = 1.0 / static_cast<double>(vertices.size());
    total += sum * inv_n;
    if (gradient == nullptr) continue;
    // J_point_wrt_pose(X) = J(X0) + [axis_d x (X - X0)]_d on the part's chain
    // (X0 = the primitive centre), so the sum over a part's vertices of
    // dDT/dX * J(X) needs one Jacobian per part:
    //   sum_g^T J(X0) + axis_d . sum_v (X_v - X0) x dDT/dX_v.
    for (int p = 0; p < num_parts; ++p) {
      if (!touched[p]) continue;
      const sq::Part part = static_cast<sq::Part>(p);
      PoseJacobian J0;
      sq::PointJacobianWrtPose(body, part, body.world_from_primitive[p].translation(), &J0);
      Gradient25 g = J0.transpose() * sum_g[p];
      const auto& chain = model_->ChainDofs(part);
      for (int d = 3; d < sq::kFullBodyPoseDim; ++d) {
        if (chain.test(d)) g[d] += body.dof_axis[d].dot(sum_m[p]);
      }
      *gradient += inv_n * g;
    }
  }
  const double inv_c = 1.0 / static_cast<double>(views.size());
  if (gradient != nullptr) *gradient *= inv_c;
  return total * inv_c;
}

double ContourObjective::Evaluate(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views,
                                  const RimSet& rim,
                                  Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>* gradient) const {
  if (!pose.IsFinite()) throw std::invalid_argument("ContourObjective::Evaluate: pose is not finite");
  Gradient25 g;
  const double e = EvaluateOnBody(sq::PoseBody(model_->shape(), pose), views, rim,
                                  gradient != nullptr ? &g : nullptr);
  if (gradient != nullptr) *gradient = g.head<sq::kUpperBodyPoseDim>();
  return e;
}

double ContourObjective::Evaluate(const sq::FullBodyPose& pose, std::span<const DistanceMap> views,
                                  const RimSet& rim, Gradient25* gradient) const {
  if (!model_->options().full_body) {
    throw std::invalid_argument(
        "ContourObjective::Evaluate: a full-body pose needs a ContourModel with full_body = true");
  }
  if (!pose.IsFinite()) throw std::invalid_argument("ContourObjective::Evaluate: pose is not finite");
  return EvaluateOnBody(sq::PoseBody(model_->shape(), pose), views, rim, gradient);
}

double ContourObjective::Evaluate(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views,
                                  Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>* gradient,
                                  std::mt19937* rng, double fraction) {
  const RimSet rim = FindRim(pose, views, rng, fraction);
  return Evaluate(pose, views, rim, gradient);
}

std::vector<Eigen::Vector3d> ContourObjective::RimPoints(const sq::UpperBodyPose& pose, const RimSet& rim,
                                                         int view) const {
  if (view < 0 || view >= static_cast<int>(rim.per_view.size())) {
    throw std::invalid_argument("ContourObjective::RimPoints: view " + std::to_string(view) +
                                " out of range");
  }
  const sq::PosedBody body = sq::PoseBody(model_->shape(), pose);
  std::vector<Eigen::Vector3d> points;
  points.reserve(rim.per_view[view].size());
  for (const RimVertex& rv : rim.per_view[view]) {
    if (rv.part < 0 || rv.part >= body.num_parts) {
      throw std::invalid_argument("ContourObjective::RimPoints: rim vertex part out of range");
    }
    const PartVertices& pv = model_->Vertices(sq::TypeOf(static_cast<sq::Part>(rv.part)));
    points.push_back(body.world_from_primitive[rv.part] * pv.points.at(rv.index));
  }
  return points;
}

}  // namespace mvpose::adapt
