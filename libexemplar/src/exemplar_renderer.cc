// Orthographic silhouette exemplars (method/exemplar.md §3) and the
// exemplar <-> world pose embedding (method/mvpose.md §3 step 6).
#include "mvpose/exemplar/exemplar_renderer.h"

#include <algorithm>
#include <cmath>
#include <mutex>
#include <numbers>
#include <stdexcept>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/raycaster.h"

namespace mvpose::exemplar {
namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;

// world_from_pose rotation A of the torso angles (docs/body-model.md §2).
Eigen::Matrix3d WorldFromPoseFrame() {
  Eigen::Matrix3d A;
  A << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  return A;
}

Eigen::Matrix3d ZYZ(double phi, double theta, double psi) {
  return (Eigen::AngleAxisd(phi, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(theta, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(psi, Eigen::Vector3d::UnitZ()))
      .toRotationMatrix();
}

// Z-Y-Z angles of a rotation with theta in [0, pi]; at the singular
// theta = 0 or pi, phi = 0 and psi carries the whole rotation about z.
void ZYZAngles(const Eigen::Matrix3d& M, double* phi, double* theta, double* psi) {
  const double s = std::hypot(M(0, 2), M(1, 2));
  *theta = std::atan2(s, M(2, 2));
  if (s > 1e-12) {
    *phi = std::atan2(M(1, 2), M(0, 2));
    *psi = std::atan2(M(2, 1), -M(2, 0));
  } else {
    *phi = 0.0;
    *psi = std::atan2(M(1, 0), M(1, 1));
  }
}

// Applies the world rotation Rz(yaw) to the torso (and so to the whole body
// about the torso centre).
sq::UpperBodyPose RotateTorso(const sq::UpperBodyPose& pose, double yaw) {
  namespace pi = sq::pose_index;
  const Eigen::Matrix3d A = WorldFromPoseFrame();
  const Eigen::Matrix3d world_from_torso =
      Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * A *
      ZYZ(pose[pi::kTorsoPhi], pose[pi::kTorsoTheta], pose[pi::kTorsoPsi]);
  sq::UpperBodyPose out = pose;
  double phi = 0, theta = 0, psi = 0;
  ZYZAngles(A.transpose() * world_from_torso, &phi, &theta, &psi);
  out[pi::kTorsoPhi] = phi;
  out[pi::kTorsoTheta] = theta;
  out[pi::kTorsoPsi] = psi;
  return out;
}

int OrientationBinOf(double gx, double gy, int bins) {
  if (gx == 0.0 && gy == 0.0) return 0;
  double a = std::atan2(gy, gx);
  if (a < 0) a += std::numbers::pi;
  if (a >= std::numbers::pi) a -= std::numbers::pi;
  const int b = static_cast<int>(std::floor(a / (std::numbers::pi / bins)));
  return std::clamp(b, 0, bins - 1);
}

// Distance from the torso centre beyond which no upper-body surface point
// can lie, for any pose: the longest chain of joint offsets plus the
// largest primitive extent.
double BodyReach(const sq::BodyShape& shape) {
  using sq::Part;
  using sq::PartType;
  auto extent = [&](PartType t) {
    const auto& p = shape[t];
    const double taper = 1.0 + std::max(std::abs(p.tx), std::abs(p.ty));
    return std::sqrt(std::pow(std::max(p.a1, p.a2) * taper, 2) * 2 + p.a3 * p.a3);
  };
  const double torso = extent(PartType::kTorso);
  const double head = JointOffset(shape, Part::kNeck).norm() + JointOffset(shape, Part::kHead).norm() +
                      2.0 * extent(PartType::kHead);
  const double arm = JointOffset(shape, Part::kLeftUpperArm).norm() +
                     JointOffset(shape, Part::kLeftLowerArm).norm() +
                     JointOffset(shape, Part::kLeftHand).norm() + 2.0 * extent(PartType::kHand) +
                     extent(PartType::kUpperArm) + extent(PartType::kLowerArm);
  return std::max({torso, head, arm});
}

}  // namespace

bool ExemplarViewOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(pixels_per_metre > 0.0 && pixels_per_metre <= 4000.0)) {
    return fail("pixels_per_metre must be in (0, 4000] (exemplar offsets are 16-bit)");
  }
  if (!(elevation_deg > -90.0 && elevation_deg < 90.0)) return fail("elevation_deg must be in (-90, 90)");
  if (orientation_bins < 1 || orientation_bins >= kNoEdge) return fail("orientation_bins must be in [1, 254]");
  if (!(mesh_spacing > 0.0 && std::isfinite(mesh_spacing))) return fail("mesh_spacing must be > 0");
  if (!(blur_sigma > 0.0 && blur_sigma <= 10.0)) return fail("blur_sigma must be in (0, 10]");
  return true;
}

struct ExemplarRenderer::Impl {
  ExemplarViewOptions options;
  sq::BodyShape shape;
  std::unique_ptr<sq::Raycaster> raycaster;
  Eigen::Matrix3d cam_from_world;
  int half = 0;  // origin pixel (half, half), image side 2 * half + 1

  // Scenes are not safe for concurrent SetPose(): each call borrows one.
  mutable std::mutex pool_mutex;
  mutable std::vector<std::unique_ptr<sq::Raycaster::Scene>> pool;

  std::unique_ptr<sq::Raycaster::Scene> Acquire() const {
    {
      std::lock_guard<std::mutex> lock(pool_mutex);
      if (!pool.empty()) {
        auto s = std::move(pool.back());
        pool.pop_back();
        return s;
      }
    }
    return raycaster->NewScene();
  }
  void Release(std::unique_ptr<sq::Raycaster::Scene> s) const {
    std::lock_guard<std::mutex> lock(pool_mutex);
    pool.push_back(std::move(s));
  }

  // The silhouette over its bounding rectangle (image coordinates).
  sq::RoiImage<std::uint8_t> Render(const sq::UpperBodyPose& pose) const {
    if (!pose.IsFinite()) throw std::invalid_argument("ExemplarRenderer: pose is not finite");
    const int side = 2 * half + 1;
    const sq::View view = sq::View::Orthographic(cam_from_world, pose.position(), options.pixels_per_metre,
                                                 side, side, Eigen::Vector2d(half, half));
    auto scene = Acquire();
    scene->SetPose(sq::PoseBody(shape, pose));
    const sq::PixelRect roi = scene->BoundingRect(view);
    sq::RoiImage<std::uint8_t> sil = scene->Silhouette(view, roi);
    Release(std::move(scene));
    return sil;
  }
};

ExemplarRenderer::ExemplarRenderer(const sq::BodyShape& shape, const ExemplarViewOptions& options)
    : impl_(std::make_unique<Impl>()) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("ExemplarRenderer: invalid options: " + why);
  if (!shape.IsValid(&why)) throw std::invalid_argument("ExemplarRenderer: invalid shape: " + why);
  Impl& m = *impl_;
  m.options = options;
  m.shape = shape;
  sq::RaycasterOptions ro;
  ro.mesh_spacing = options.mesh_spacing;
  m.raycaster = std::make_unique<sq::Raycaster>(shape, ro);
  // Rows: image right (world +y), image down, view direction d_E.
  const double el = options.elevation_deg * kDegToRad;
  const Eigen::Vector3d forward(-std::cos(el), 0.0, -std::sin(el));
  const Eigen::Vector3d right(0.0, 1.0, 0.0);
  const Eigen::Vector3d down = forward.cross(right);
  m.cam_from_world.row(0) = right.transpose();
  m.cam_from_world.row(1) = down.transpose();
  m.cam_from_world.row(2) = forward.transpose();
  m.half = static_cast<int>(std::ceil(BodyReach(shape) * options.pixels_per_metre)) + 4;
  if (m.half > 16000) throw std::invalid_argument("ExemplarRenderer: pixels_per_metre too large for 16-bit offsets");
}

ExemplarRenderer::~ExemplarRenderer() = default;
ExemplarRenderer::ExemplarRenderer(ExemplarRenderer&&) noexcept = default;
ExemplarRenderer& ExemplarRenderer::operator=(ExemplarRenderer&&) noexcept = default;

const ExemplarViewOptions& ExemplarRenderer::options() const { return impl_->options; }
int ExemplarRenderer::ImageSize() const { return 2 * impl_->half + 1; }
Eigen::Vector3d ExemplarRenderer::ViewDirection() const { return impl_->cam_from_world.row(2).transpose(); }

cv::Mat1b ExemplarRenderer::Silhouette(const sq::UpperBodyPose& pose_exemplar_frame, cv::Point* origin_pixel) const {
  const Impl& m = *impl_;
  const sq::RoiImage<std::uint8_t> sil = m.Render(pose_exemplar_frame);
  cv::Mat1b image = cv::Mat1b::zeros(ImageSize(), ImageSize());
  for (int y = sil.roi.y; y < sil.roi.y_end(); ++y) {
    for (int x = sil.roi.x; x < sil.roi.x_end(); ++x) image(y, x) = sil.at(x, y);
  }
  if (origin_pixel) *origin_pixel = cv::Point(m.half, m.half);
  return image;
}

std::vector<EdgePoint> ExemplarRenderer::Render(const sq::UpperBodyPose& pose_exemplar_frame) const {
  const Impl& m = *impl_;
  const sq::RoiImage<std::uint8_t> sil = m.Render(pose_exemplar_frame);
  if (sil.empty()) return {};
  // Pad the roi so that the blur sees the background around the body.
  const int pad = 2 + static_cast<int>(std::ceil(3.0 * m.options.blur_sigma));
  const int w = sil.roi.width + 2 * pad, h = sil.roi.height + 2 * pad;
  cv::Mat1b mask = cv::Mat1b::zeros(h, w);
  for (int y = 0; y < sil.roi.height; ++y) {
    const std::uint8_t* src = sil.data.data() + static_cast<std::size_t>(y) * sil.roi.width;
    std::copy(src, src + sil.roi.width, mask.ptr<std::uint8_t>(y + pad) + pad);
  }
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_LIST, cv::CHAIN_APPROX_NONE);

  cv::Mat1f blurred, gx, gy;
  mask.convertTo(blurred, CV_32F, 1.0 / 255.0);
  cv::GaussianBlur(blurred, blurred, cv::Size(0, 0), m.options.blur_sigma, m.options.blur_sigma,
                   cv::BORDER_CONSTANT);
  cv::Sobel(blurred, gx, CV_32F, 1, 0, 3, 1.0, 0.0, cv::BORDER_CONSTANT);
  cv::Sobel(blurred, gy, CV_32F, 0, 1, 3, 1.0, 0.0, cv::BORDER_CONSTANT);

  // Local pixel (x, y) -> offset from the origin pixel (half, half).
  const int dx = sil.roi.x - pad - m.half, dy = sil.roi.y - pad - m.half;
  cv::Mat1b seen = cv::Mat1b::zeros(h, w);
  std::vector<EdgePoint> points;
  for (const auto& contour : contours) {
    for (const cv::Point& p : contour) {
      if (seen(p.y, p.x)) continue;
      seen(p.y, p.x) = 1;
      EdgePoint e;
      e.x = static_cast<std::int16_t>(p.x + dx);
      e.y = static_cast<std::int16_t>(p.y + dy);
      e.bin = static_cast<std::uint8_t>(OrientationBinOf(gx(p.y, p.x), gy(p.y, p.x), m.options.orientation_bins));
      points.push_back(e);
    }
  }
  return points;
}

double ExemplarYaw(const Eigen::Vector3d& ray_world) {
  if (!ray_world.allFinite()) throw std::invalid_argument("ExemplarYaw: ray_world is not finite");
  const double horizontal = std::hypot(ray_world.x(), ray_world.y());
  if (!(horizontal > 1e-9 * ray_world.norm()) || horizontal == 0.0) {
    throw std::invalid_argument("ExemplarYaw: ray_world is vertical (no ground projection)");
  }
  // Rz(yaw) * (-1, 0) must point along (ray_x, ray_y).
  return std::atan2(-ray_world.y(), -ray_world.x());
}

sq::UpperBodyPose ExemplarPoseToWorld(const sq::UpperBodyPose& pose_exemplar, const Eigen::Vector3d& ray_world,
                                      const Eigen::Vector3d& position) {
  if (!pose_exemplar.IsFinite() || !position.allFinite()) {
    throw std::invalid_argument("ExemplarPoseToWorld: pose or position is not finite");
  }
  sq::UpperBodyPose out = RotateTorso(pose_exemplar, ExemplarYaw(ray_world));
  out.set_position(position);
  return out;
}

sq::UpperBodyPose WorldPoseToExemplar(const sq::UpperBodyPose& pose_world, const Eigen::Vector3d& ray_world) {
  if (!pose_world.IsFinite()) throw std::invalid_argument("WorldPoseToExemplar: pose is not finite");
  sq::UpperBodyPose out = RotateTorso(pose_world, -ExemplarYaw(ray_world));
  out.set_position(Eigen::Vector3d::Zero());
  return out;
}

}  // namespace mvpose::exemplar
