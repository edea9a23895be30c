// The observations of one frame that the batch shape adaptation and the
// frame selection work on (method/adapt.md §B): the frame's full-body pose
// estimate and, per camera, the scene-edge distance transform (and, for the
// texture-variance term E_t, a smoothed colour image on the same index
// grid).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mvpose/adapt/contour_objective.h"
#include "mvpose/sq/pose.h"

namespace mvpose::adapt {

struct AdaptationView {
  // Scene edges of this camera; DistanceMap::camera is the camera.
  DistanceMap distance;
  // Optional: the colour channels t_h of (S7) (CV_32FC3) over the same index
  // grid as distance.dt (index = scale * pixel - offset). Empty = this view
  // does not contribute to E_t.
  cv::Mat3f colour;
  // Optional: the person's silhouette outline, points in the DT index
  // coordinates of `distance` (for E_o, ShapeObjectiveOptions::
  // outline_weight). Empty = this view does not contribute to E_o.
  std::vector<Eigen::Vector2f> outline;
};

struct AdaptationFrame {
  int frame = 0;               // the dataset frame index (for reports)
  sq::FullBodyPose pose;       // the initial full-body pose (world frame)
  std::vector<AdaptationView> views;
};

}  // namespace mvpose::adapt
