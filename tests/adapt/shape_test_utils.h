// Synthetic scenes for the shape-adaptation suites: a known "true" shape a
// few centimetres off the generic one, full-body test poses, and per frame
// and reference camera the distance map of the true body's ray-cast
// outline (and optionally a smoothed colour image of a surface-attached
// pattern on the same index grid).
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <numbers>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "adapt_test_utils.h"
#include "mvpose/adapt/adaptation_frame.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/raycaster.h"

namespace mvpose::testing {

// Generic() with a few centimetres changed in most parts (the kind of
// difference between two adult men).
inline sq::BodyShape TrueShape() {
  using sq::PartType;
  sq::BodyShape s = sq::BodyShape::Generic();
  s[PartType::kTorso].a1 += 0.02;
  s[PartType::kTorso].a2 -= 0.015;
  s[PartType::kTorso].a3 += 0.02;
  s[PartType::kHead].a3 += 0.01;
  s[PartType::kUpperArm].a1 += 0.008;
  s[PartType::kUpperArm].a2 += 0.008;
  s[PartType::kUpperArm].a3 += 0.02;
  s[PartType::kLowerArm].a1 -= 0.006;
  s[PartType::kLowerArm].a2 -= 0.006;
  s[PartType::kLowerArm].a3 -= 0.015;
  s[PartType::kUpperLeg].a1 += 0.01;
  s[PartType::kUpperLeg].a2 += 0.01;
  s[PartType::kUpperLeg].a3 += 0.02;
  s[PartType::kLowerLeg].a3 -= 0.015;
  return s;
}

// Frame k of a set of distinct full-body poses around TestPose(): heading,
// arms and legs vary with k.
inline sq::FullBodyPose ShapeTestPose(int k) {
  namespace pi = sq::pose_index;
  constexpr double kDeg = std::numbers::pi / 180;
  sq::FullBodyPose p = TestPose().ToFullBody();
  const double phase = 0.9 * k;
  p[pi::kTorsoPsi] += 25 * kDeg * std::sin(phase);
  p[pi::kLeftShoulderTheta] += 20 * kDeg * std::sin(phase + 1);
  p[pi::kRightShoulderTheta] += 20 * kDeg * std::cos(phase);
  p[pi::kLeftElbow] += 25 * kDeg * std::sin(phase + 2);
  p[pi::kRightElbow] += 25 * kDeg * std::cos(phase + 0.5);
  p[pi::kLeftHipTheta] = 20 * kDeg * (1 + std::sin(phase));
  p[pi::kLeftHipPhi] = 10 * kDeg;
  p[pi::kRightHipTheta] = 15 * kDeg * (1 + std::cos(phase));
  p[pi::kRightHipPhi] = -10 * kDeg;
  p[pi::kLeftKnee] = 30 * kDeg * (1 + std::sin(phase + 1));
  p[pi::kRightKnee] = 25 * kDeg * (1 + std::cos(phase + 1));
  return p;
}

// The observations of `poses` of `shape` in the reference cameras. The
// cameras live here (the distance maps point to them): keep the scene
// alive, do not copy it.
struct ShapeScene {
  std::unique_ptr<std::vector<sq::Camera>> cameras;
  std::vector<adapt::AdaptationFrame> frames;
  // The scene silhouettes (full image size, 255 = body) per frame and view.
  std::vector<std::vector<cv::Mat1b>> silhouettes;
};

// A smooth colour pattern attached to the primitive surface (0..255).
inline cv::Vec3f SurfaceColour(int part, const Eigen::Vector3f& local) {
  const float base = 40.0f + 12.0f * static_cast<float>(part);
  return {base + 60.0f * std::sin(18.0f * local.x() + 11.0f * local.z()),
          base + 60.0f * std::sin(15.0f * local.y() - 9.0f * local.z() + 1.0f),
          base + 60.0f * std::cos(13.0f * local.z() + 7.0f * local.x())};
}

inline ShapeScene MakeShapeScene(const sq::BodyShape& shape,
                                 const std::vector<sq::FullBodyPose>& poses, float truncation,
                                 bool with_colour, int margin = 40) {
  ShapeScene out;
  out.cameras = std::make_unique<std::vector<sq::Camera>>(sq::ReferenceRig());
  const sq::Raycaster raycaster(shape);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    adapt::AdaptationFrame frame;
    frame.frame = static_cast<int>(i);
    frame.pose = poses[i];
    const sq::PosedBody body = sq::PoseBody(shape, poses[i]);
    const auto scene = raycaster.NewScene(body);
    std::vector<cv::Mat1b> silhouettes;
    for (const sq::Camera& camera : *out.cameras) {
      const sq::View view = sq::View::Perspective(camera);
      const sq::PixelRect roi =
          scene->BoundingRect(view).Expanded(margin).Intersect(view.ImageRect());
      cv::Mat1b edges(roi.height, roi.width, std::uint8_t{0});
      adapt::AdaptationView v;
      int k = 0;
      for (const Eigen::Vector2i& p : scene->Outline(view, roi)) {
        edges(p.y() - roi.y, p.x() - roi.x) = 255;
        // Every second outline pixel is an outline point of E_o.
        if (k++ % 2 == 0) v.outline.emplace_back(static_cast<float>(p.x() - roi.x), static_cast<float>(p.y() - roi.y));
      }
      v.distance = adapt::MakeDistanceMap(&camera, edges, cv::Point(roi.x, roi.y), 1.0, truncation);
      cv::Mat1b silhouette(camera.height(), camera.width(), std::uint8_t{0});
      const sq::RoiImage<std::uint8_t> sil = scene->Silhouette(view, roi);
      for (int y = sil.roi.y; y < sil.roi.y_end(); ++y) {
        for (int x = sil.roi.x; x < sil.roi.x_end(); ++x) silhouette(y, x) = sil.at(x, y);
      }
      silhouettes.push_back(silhouette);
      if (with_colour) {
        const sq::Raycaster::Scene::RenderBuffers r = scene->Render(view, roi);
        cv::Mat3f colour(roi.height, roi.width, cv::Vec3f(0, 0, 0));
        for (int y = r.part.roi.y; y < r.part.roi.y_end(); ++y) {
          for (int x = r.part.roi.x; x < r.part.roi.x_end(); ++x) {
            const int part = r.part.at(x, y);
            if (part < 0) continue;
            const Eigen::Vector3d local =
                body.world_from_primitive[part].inverse() * r.point.at(x, y).cast<double>();
            colour(y - roi.y, x - roi.x) = SurfaceColour(part, local.cast<float>());
          }
        }
        cv::GaussianBlur(colour, v.colour, cv::Size(7, 7), 1.5);
      }
      frame.views.push_back(std::move(v));
    }
    out.frames.push_back(std::move(frame));
    out.silhouettes.push_back(std::move(silhouettes));
  }
  return out;
}

}  // namespace mvpose::testing
