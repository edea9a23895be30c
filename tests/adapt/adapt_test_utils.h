// Shared fixtures for the libadapt suites: distance maps of a pose's
// ray-cast outline in the reference cameras, and a test pose.
#pragma once

#include <cstdint>
#include <numbers>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mvpose/adapt/contour_objective.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/raycaster.h"

namespace mvpose::testing {

// Synthetic views: the ray-cast outline of a pose in the three reference
// cameras, as edges of a distance transform over the body's bounding box
// plus a margin.
struct SyntheticViews {
  std::vector<sq::Camera> cameras;
  std::vector<adapt::DistanceMap> maps;
};

inline SyntheticViews MakeViews(const sq::Raycaster& raycaster, const sq::UpperBodyPose& pose, float truncation,
                                int margin = 60) {
  SyntheticViews out;
  out.cameras = sq::ReferenceRig();
  const auto scene = raycaster.NewScene(sq::PoseBody(raycaster.shape(), pose));
  for (const sq::Camera& camera : out.cameras) {
    const sq::View view = sq::View::Perspective(camera);
    const sq::PixelRect roi = scene->BoundingRect(view).Expanded(margin).Intersect(view.ImageRect());
    cv::Mat1b edges(roi.height, roi.width, std::uint8_t{0});
    for (const Eigen::Vector2i& p : scene->Outline(view, roi)) edges(p.y() - roi.y, p.x() - roi.x) = 255;
    out.maps.push_back(adapt::MakeDistanceMap(&camera, edges, cv::Point(roi.x, roi.y), 1.0, truncation));
  }
  return out;
}

// A pose with the arms apart from the torso in all three views.
inline sq::UpperBodyPose TestPose() {
  namespace pi = sq::pose_index;
  constexpr double kDeg = std::numbers::pi / 180;
  sq::UpperBodyPose p =
      sq::UpperBodyPose::Canonical(sq::GetReferenceRigInfo().axes_meeting_point_world);
  p[pi::kTorsoPhi] = 85 * kDeg;
  p[pi::kTorsoTheta] = 95 * kDeg;
  p[pi::kTorsoPsi] = 40 * kDeg;
  p[pi::kHeadPhi] = -10 * kDeg;
  p[pi::kHeadPsi] = 15 * kDeg;
  p[pi::kLeftShoulderPhi] = 20 * kDeg;
  p[pi::kLeftShoulderTheta] = 70 * kDeg;
  p[pi::kLeftShoulderPsi] = 10 * kDeg;
  p[pi::kLeftElbow] = 40 * kDeg;
  p[pi::kRightShoulderPhi] = -10 * kDeg;
  p[pi::kRightShoulderTheta] = 110 * kDeg;
  p[pi::kRightShoulderPsi] = 30 * kDeg;
  p[pi::kRightElbow] = 60 * kDeg;
  return p;
}

}  // namespace mvpose::testing
