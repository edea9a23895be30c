// The contour objective E_s of the local pose optimisation (method/mvpose.md
// (M7), method/adapt.md (S2)-(S6)): the mean, over views, of the mean
// bilinear distance-transform value at the projected occluding-contour
// ("rim") vertices of the posed body model, and its closed-form gradient
// with respect to the pose,
//   dE_s/dpose = mean_c mean_v  dDT/dpixel * J_pixel_wrt_point * J_point_wrt_pose
// with the rim set held fixed (method/adapt.md E.11).
//
// Vertices: equal-distance samples (method/superquadric.md (Q12)) of every
// part, at spacing D_vertex, computed once per shape in the primitive
// frames. Rim vertices (Q13): the vertex with the smaller |g| of every
// lattice-neighbour pair whose g = n . (X - C) differ in sign, C being the
// camera centre, kept if no part of the body hides it (a ray cast with
// sq::Raycaster::Scene::Visible).
//
// Units: metres and radians; distance-transform values are in the pixels of
// the (scaled) image the transform was computed on, as stored.
#pragma once

#include <array>
#include <bitset>
#include <cstdint>
#include <memory>
#include <random>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mvpose/sq/body.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/pose.h"
#include "mvpose/sq/raycaster.h"
#include "mvpose/sq/superquadric.h"

namespace mvpose::adapt {

// A distance transform of one view's scene edges over a region of that
// view's scaled image. A pixel p of the original image (as given by
// camera->Project) maps to the DT index
//   (scale * p.x - offset.x, scale * p.y - offset.y)
// (integer indices at the centres of DT cells; note that cv::resize with
// factor s maps p to s (p + 0.5) - 0.5 instead, a shift of 0.5 (s - 1)
// pixels: fold it into `offset` if it matters). Outside dt the value is
// `truncation`; values inside are clamped to it, so the look-up is
// continuous across the region's border. The camera is not owned and must
// outlive every use.
struct DistanceMap {
  const sq::Camera* camera = nullptr;
  cv::Mat1f dt;
  cv::Point offset;
  double scale = 1;
  float truncation = 0;

  // scale * pixel - offset.
  Eigen::Vector2d ToIndex(const Eigen::Vector2d& pixel) const;

  // Bilinear look-up (method/adapt.md (S3)) at original-image pixel `pixel`;
  // *gradient (if not null) is d value / d pixel in original pixels, i.e.
  // scale times (S6). A non-finite pixel gives truncation and a zero
  // gradient.
  double Lookup(const Eigen::Vector2d& pixel, Eigen::Vector2d* gradient = nullptr) const;

  // A camera is set, scale is finite and > 0 and truncation finite and
  // >= 0; otherwise false and *why says which. The dt values are not
  // scanned (cheap enough to call per evaluation); +inf is fine (clamped).
  bool IsValid(std::string* why = nullptr) const;
};

// The Euclidean distance transform (cv::distanceTransform, DIST_L2, precise
// mask) of an edge mask (CV_8UC1, non-zero = edge) covering the region that
// starts at `offset` in the view's scaled image. An edge mask without edges
// gives a transform that is `truncation` everywhere. Throws
// std::invalid_argument for a null camera, an empty mask or a mask of another
// type, or invalid scale / truncation.
DistanceMap MakeDistanceMap(const sq::Camera* camera, const cv::Mat& edge_mask, cv::Point offset,
                            double scale, float truncation);

// Which vertex of a lattice-neighbour pair with a sign change of g (Q13)
// is a rim vertex (method/superquadric.md open point 9).
enum class RimChoice {
  // The one facing the camera (g < 0). A back-facing vertex lies behind its
  // own part's contour: the ray to it passes through the part, so the
  // visibility test would drop it anyway (unless within the tolerance), and
  // which ones survive would depend on the tolerance.
  kFrontFacing,
  // The one with the smaller |g| (closer to the exact contour), the
  // method note's proposal.
  kSmallerAbsG,
};

struct ContourModelOptions {
  // D_vertex (metres): the vertex spacing of the equal-distance sampling
  // (method/adapt.md: 6 -> 2 cm; 2 cm for the local pose optimisation).
  double vertex_spacing = 0.02;
  // Sample the 15 full-body parts (for FullBodyPose evaluations); otherwise
  // the 9 upper-body parts.
  bool full_body = false;
  RimChoice rim_choice = RimChoice::kFrontFacing;
  // A rim vertex is visible if nothing of the body lies on the segment from
  // the camera centre to it, shortened by this much (metres) at its end
  // (rim rays graze the vertex's own surface).
  double visibility_tolerance = 0.005;
  // sq::RaycasterOptions::mesh_spacing of the raycaster built for the
  // visibility test (when the model builds its own).
  double raycaster_mesh_spacing = 0.01;

  bool IsValid(std::string* why = nullptr) const;
};

// The vertices of one part type in its primitive frame.
struct PartVertices {
  sq::SurfaceSampling sampling;
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector3d> normals;  // unit, outward
  std::vector<double> normal_dot_point;  // normals[i] . points[i]
  std::vector<std::pair<int, int>> neighbours;  // sampling.NeighbourPairs()
};

// Everything about one body shape that the objective needs and that does
// not depend on the pose: the vertex samples and the raycaster. Immutable
// after construction; share it (std::shared_ptr) between threads.
class ContourModel {
 public:
  // Builds its own sq::Raycaster for `shape`. Throws std::invalid_argument
  // for an invalid shape or options.
  explicit ContourModel(const sq::BodyShape& shape, const ContourModelOptions& options = {});
  // Uses an existing raycaster (and its shape); options.raycaster_mesh_spacing
  // is ignored. Throws std::invalid_argument for a null raycaster.
  explicit ContourModel(std::shared_ptr<const sq::Raycaster> raycaster,
                        const ContourModelOptions& options = {});

  const sq::BodyShape& shape() const { return raycaster_->shape(); }
  const ContourModelOptions& options() const { return options_; }
  const sq::Raycaster& raycaster() const { return *raycaster_; }
  const std::shared_ptr<const sq::Raycaster>& shared_raycaster() const { return raycaster_; }
  // 9 or 15 (options.full_body).
  int num_parts() const { return num_parts_; }

  const PartVertices& Vertices(sq::PartType type) const { return vertices_[static_cast<int>(type)]; }
  // Vertices over the model's parts (left and right counted separately).
  int NumVertices() const;

  // The rotational pose DOFs that move `part` (its kinematic chain).
  const std::bitset<sq::kFullBodyPoseDim>& ChainDofs(sq::Part part) const {
    return chain_dofs_[static_cast<int>(part)];
  }

 private:
  void Init();

  ContourModelOptions options_;
  std::shared_ptr<const sq::Raycaster> raycaster_;
  int num_parts_ = sq::kNumUpperBodyParts;
  std::array<PartVertices, sq::kNumPartTypes> vertices_;
  std::array<std::bitset<sq::kFullBodyPoseDim>, sq::kNumFullBodyParts> chain_dofs_;
};

// One rim vertex: a part and the index of the vertex in that part type's
// PartVertices.
struct RimVertex {
  std::int16_t part = 0;  // sq::Part
  std::int32_t index = 0;
};

// The rim vertices per view (in the order of the views), frozen for one or
// more evaluations.
struct RimSet {
  std::vector<std::vector<RimVertex>> per_view;

  int Total() const;
};

// The default fraction of the rim vertices a stochastic evaluation uses
// (method/adapt.md B5: a random third per iteration).
inline constexpr double kDefaultRimFraction = 1.0 / 3.0;

// E_s for one body shape. Owns a ray-casting scene, so an instance must not
// be used by two threads at once (FindRim poses the scene); use one
// instance per thread, all sharing one ContourModel.
class ContourObjective {
 public:
  // Throws std::invalid_argument for a null model.
  explicit ContourObjective(std::shared_ptr<const ContourModel> model);
  ~ContourObjective();
  ContourObjective(ContourObjective&&) noexcept;
  ContourObjective& operator=(ContourObjective&&) noexcept;

  const ContourModel& model() const { return *model_; }
  const std::shared_ptr<const ContourModel>& shared_model() const { return model_; }

  // The visible rim vertices (Q13) of the body in `pose` for each view.
  // With `rng`, each view keeps a random subset of ceil(fraction * n) of
  // its n rim vertices (drawn before the visibility test, which is then
  // cast for that subset only). Throws std::invalid_argument for an invalid
  // view, a fraction outside (0, 1], or (full-body overload) a model without
  // full_body.
  RimSet FindRim(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views,
                 std::mt19937* rng = nullptr, double fraction = kDefaultRimFraction);
  RimSet FindRim(const sq::FullBodyPose& pose, std::span<const DistanceMap> views,
                 std::mt19937* rng = nullptr, double fraction = kDefaultRimFraction);

  // (M7) E_s at `pose` on the frozen rim set `rim` (from FindRim with the
  // same views, at this or another pose), and its gradient. A view without
  // rim vertices contributes `truncation` with zero gradient; a vertex
  // behind the camera contributes truncation. Throws std::invalid_argument
  // if rim does not match the views.
  double Evaluate(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views, const RimSet& rim,
                  Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>* gradient = nullptr) const;
  double Evaluate(const sq::FullBodyPose& pose, std::span<const DistanceMap> views, const RimSet& rim,
                  Eigen::Matrix<double, sq::kFullBodyPoseDim, 1>* gradient = nullptr) const;

  // FindRim at `pose`, then Evaluate there.
  double Evaluate(const sq::UpperBodyPose& pose, std::span<const DistanceMap> views,
                  Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>* gradient = nullptr,
                  std::mt19937* rng = nullptr, double fraction = kDefaultRimFraction);

  // World positions of the rim vertices of `view` at `pose` (for overlays
  // and tests).
  std::vector<Eigen::Vector3d> RimPoints(const sq::UpperBodyPose& pose, const RimSet& rim,
                                         int view) const;

 private:
  RimSet FindRimOnBody(const sq::PosedBody& body, std::span<const DistanceMap> views,
                       std::mt19937* rng, double fraction);
  double EvaluateOnBody(const sq::PosedBody& body, std::span<const DistanceMap> views,
                        const RimSet& rim, Eigen::Matrix<double, sq::kFullBodyPoseDim, 1>* gradient) const;

  std::shared_ptr<const ContourModel> model_;
  std::unique_ptr<sq::Raycaster::Scene> scene_;
};

}  // namespace mvpose::adapt
