// Orthographic silhouette exemplars of the upper body (method/exemplar.md
// §3) and the embedding of exemplar-frame poses into the world
// (method/mvpose.md §3 step 6, (M2)).
//
// The exemplar frame E: z up (world up); the exemplar camera is
// orthographic and looks along d_E = (-cos(el), 0, -sin(el)) (from the +x
// side, el below the horizontal), so a torso with psi_t = 0 (facing +x)
// faces the camera. Image x is world +y_E (the person's left for psi_t = 0),
// image y points down. The exemplar origin is the projected torso centre.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mvpose/exemplar/edge_point.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"

namespace mvpose::exemplar {

struct ExemplarViewOptions {
  // Exemplar scale (method/exemplar.md §3 leaves it open): 80 px/m makes the
  // generic torso (0.52 m) about 42 px tall.
  double pixels_per_metre = 80.0;
  // Viewing direction below the horizontal, degrees, in (-90, 90).
  double elevation_deg = 15.0;
  int orientation_bins = kDefaultOrientationBins;  // 1..254
  double mesh_spacing = 0.01;                      // sq::RaycasterOptions::mesh_spacing, metres
  // Gaussian pre-blur of the silhouette before the Sobel gradient that gives
  // the orientations (as for scene edges, FeatureOptions::blur_sigma); > 0.
  double blur_sigma = 1.0;

  bool IsValid(std::string* why = nullptr) const;
};

class ExemplarRenderer {
 public:
  // Throws std::invalid_argument on an invalid shape or options.
  ExemplarRenderer(const sq::BodyShape& shape, const ExemplarViewOptions& options);
  ~ExemplarRenderer();
  ExemplarRenderer(ExemplarRenderer&&) noexcept;
  ExemplarRenderer& operator=(ExemplarRenderer&&) noexcept;
  ExemplarRenderer(const ExemplarRenderer&) = delete;
  ExemplarRenderer& operator=(const ExemplarRenderer&) = delete;

  const ExemplarViewOptions& options() const;
  // Side of the square exemplar image (pixels); the origin is its centre
  // pixel. Large enough for any upper-body pose of the shape.
  int ImageSize() const;
  // World direction of the exemplar camera's view, d_E.
  Eigen::Vector3d ViewDirection() const;

  // Outer-boundary silhouette points of the upper body (9 parts; legs not
  // rendered) in contour order (cv::findContours on the ray-cast
  // silhouette, all contours including holes, each in order; a pixel
  // visited twice is kept once), as offsets from the origin pixel, each with
  // the orientation bin of the Sobel gradient of the blurred silhouette
  // (the outward normal) modulo pi, as for scene edges. The origin is the
  // projection of the pose's root position (the torso centre). Thread-safe.
  std::vector<EdgePoint> Render(const sq::UpperBodyPose& pose_exemplar_frame) const;
  // The silhouette (255 inside) and the pixel of the origin in it.
  cv::Mat1b Silhouette(const sq::UpperBodyPose& pose_exemplar_frame, cv::Point* origin_pixel) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Rotation angle about world z that takes the exemplar frame to the world
// for a subject seen along `ray_world` (camera centre -> subject): the
// ground projection of -x_E maps onto the ground projection of the ray.
// This includes psi_corr (method/mvpose.md (M2)) because the ray, not the
// optical axis, is used. Throws std::invalid_argument for a (near) vertical
// or non-finite ray.
double ExemplarYaw(const Eigen::Vector3d& ray_world);

// Exact embedding: R_world_torso = Rz(yaw) * R_E_torso, converted back to
// Z-Y-Z angles (theta_t in [0, pi]); arms and head unchanged; root =
// position.
sq::UpperBodyPose ExemplarPoseToWorld(const sq::UpperBodyPose& pose_exemplar,
                                      const Eigen::Vector3d& ray_world,
                                      const Eigen::Vector3d& position);
// The inverse; the root is put at the origin.
sq::UpperBodyPose WorldPoseToExemplar(const sq::UpperBodyPose& pose_world,
                                      const Eigen::Vector3d& ray_world);

}  // namespace mvpose::exemplar
