#include "mvpose/exemplar/exemplar_renderer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/raycaster.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

namespace pi = sq::pose_index;
using mvpose::testing::EigenNear;
constexpr double kDeg = std::numbers::pi / 180.0;

// An asymmetric pose: left arm forward and bent, right arm lateral and raised.
sq::UpperBodyPose AsymmetricPose(double psi_t_deg) {
  sq::UpperBodyPose p = sq::UpperBodyPose::Canonical();
  p[pi::kTorsoPsi] = psi_t_deg * kDeg;
  p[pi::kHeadPsi] = 20 * kDeg;
  p[pi::kHeadPhi] = -15 * kDeg;
  p[pi::kLeftShoulderPhi] = 80 * kDeg;
  p[pi::kLeftShoulderTheta] = 80 * kDeg;
  p[pi::kLeftElbow] = 60 * kDeg;
  p[pi::kRightShoulderPhi] = -10 * kDeg;
  p[pi::kRightShoulderTheta] = 120 * kDeg;
  p[pi::kRightShoulderPsi] = 30 * kDeg;
  p[pi::kRightElbow] = 30 * kDeg;
  return p;
}

// Left and right exchanged, mirrored through the exemplar's x-z plane.
sq::UpperBodyPose Mirrored(const sq::UpperBodyPose& p) {
  sq::UpperBodyPose m = p;
  m[pi::kTorsoPsi] = -p[pi::kTorsoPsi];
  m[pi::kHeadPsi] = -p[pi::kHeadPsi];
  for (int k = 0; k < 4; ++k) {
    m[pi::kLeftShoulderPhi + k] = p[pi::kRightShoulderPhi + k];
    m[pi::kRightShoulderPhi + k] = p[pi::kLeftShoulderPhi + k];
  }
  return m;
}

double IoU(const cv::Mat1b& a, const cv::Mat1b& b) {
  cv::Mat1b i, u;
  cv::bitwise_and(a, b, i);
  cv::bitwise_or(a, b, u);
  return static_cast<double>(cv::countNonZero(i)) / std::max(1, cv::countNonZero(u));
}

// Fraction of `points` whose (mirrored) pixel is within `tol` px of a point of `reference`.
double MatchedFraction(const std::vector<EdgePoint>& points, const std::vector<EdgePoint>& reference,
                       bool mirror, int tol) {
  std::set<std::pair<int, int>> ref;
  for (const EdgePoint& e : reference) ref.insert({e.x, e.y});
  int matched = 0;
  for (const EdgePoint& e : points) {
    const int x = mirror ? -e.x : e.x;
    bool found = false;
    for (int dy = -tol; dy <= tol && !found; ++dy) {
      for (int dx = -tol; dx <= tol && !found; ++dx) found = ref.count({x + dx, e.y + dy}) > 0;
    }
    matched += found;
  }
  return static_cast<double>(matched) / std::max<std::size_t>(1, points.size());
}

class ExemplarRendererTest : public ::testing::Test {
 protected:
  ExemplarRendererTest() : shape_(sq::BodyShape::Generic()), renderer_(shape_, ExemplarViewOptions{}) {}
  sq::BodyShape shape_;
  ExemplarRenderer renderer_;
};

TEST(ExemplarViewOptions, Validation) {
  ExemplarViewOptions o;
  EXPECT_TRUE(o.IsValid());
  o.elevation_deg = 90;
  std::string why;
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_NE(why.find("elevation"), std::string::npos);
  EXPECT_THROW(ExemplarRenderer(sq::BodyShape::Generic(), o), std::invalid_argument);
  o = {};
  o.orientation_bins = 255;
  EXPECT_FALSE(o.IsValid());
}

TEST_F(ExemplarRendererTest, PointsLieOnTheSilhouetteBoundary) {
  for (const sq::UpperBodyPose& pose : {sq::UpperBodyPose::Canonical(), AsymmetricPose(30), AsymmetricPose(-120)}) {
    cv::Point o;
    const cv::Mat1b sil = renderer_.Silhouette(pose, &o);
    EXPECT_EQ(o, cv::Point(renderer_.ImageSize() / 2, renderer_.ImageSize() / 2));
    EXPECT_EQ(sil(o), 255) << "the torso centre is inside the silhouette";
    const std::vector<EdgePoint> points = renderer_.Render(pose);
    ASSERT_GT(points.size(), 100u);
    std::set<std::pair<int, int>> unique;
    for (const EdgePoint& e : points) {
      const int x = o.x + e.x, y = o.y + e.y;
      ASSERT_TRUE(x > 0 && y > 0 && x < sil.cols - 1 && y < sil.rows - 1);
      EXPECT_EQ(sil(y, x), 255);
      int outside = 0;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) outside += sil(y + dy, x + dx) == 0;
      }
      EXPECT_GT(outside, 0) << "point (" << e.x << ", " << e.y << ") is interior";
      EXPECT_LT(e.bin, kDefaultOrientationBins);
      EXPECT_TRUE(unique.insert({e.x, e.y}).second) << "duplicate point";
    }
    // Every 4-connected boundary pixel of the silhouette is a point.
    int boundary = 0, covered = 0;
    for (int y = 1; y < sil.rows - 1; ++y) {
      for (int x = 1; x < sil.cols - 1; ++x) {
        if (!sil(y, x)) continue;
        if (sil(y - 1, x) && sil(y + 1, x) && sil(y, x - 1) && sil(y, x + 1)) continue;
        ++boundary;
        covered += unique.count({x - o.x, y - o.y}) > 0;
      }
    }
    EXPECT_GE(covered, 0.99 * boundary);
    // Consecutive points of a contour are 8-neighbours (contour order).
    int adjacent = 0;
    for (std::size_t i = 1; i < points.size(); ++i) {
      adjacent += std::abs(points[i].x - points[i - 1].x) <= 1 && std::abs(points[i].y - points[i - 1].y) <= 1;
    }
    EXPECT_GE(adjacent, 0.95 * (points.size() - 1));
  }
}

TEST_F(ExemplarRendererTest, MirrorSymmetricPosesGiveMirrorSymmetricPoints) {
  const int bins = renderer_.options().orientation_bins;
  for (double psi : {0.0, 35.0, -100.0}) {
    const sq::UpperBodyPose p = AsymmetricPose(psi);
    const std::vector<EdgePoint> a = renderer_.Render(p);
    const std::vector<EdgePoint> b = renderer_.Render(Mirrored(p));
    // The mesh and the pixel grid are not exactly mirror-symmetric: allow a pixel.
    EXPECT_GE(MatchedFraction(a, b, true, 0), 0.9);
    EXPECT_GE(MatchedFraction(a, b, true, 1), 0.995);
    EXPECT_GE(MatchedFraction(b, a, true, 1), 0.995);
    // Mirroring maps a gradient angle t to pi - t: bin k -> bins - 1 - k.
    std::map<std::pair<int, int>, int> bin_of;
    for (const EdgePoint& e : b) bin_of[{e.x, e.y}] = e.bin;
    int compared = 0, equal = 0;
    for (const EdgePoint& e : a) {
      const auto it = bin_of.find({-e.x, e.y});
      if (it == bin_of.end()) continue;
      ++compared;
      const int expected = bins - 1 - e.bin;
      const int d = std::abs(it->second - expected);
      equal += std::min(d, bins - d) <= 1;
    }
    EXPECT_GE(equal, 0.97 * compared);
  }
}

TEST_F(ExemplarRendererTest, FrontalCanonicalPoseIsSymmetricAboutTheOrigin) {
  const std::vector<EdgePoint> points = renderer_.Render(sq::UpperBodyPose::Canonical());
  EXPECT_GE(MatchedFraction(points, points, true, 0), 0.95);
  EXPECT_GE(MatchedFraction(points, points, true, 1), 0.999);
  int min_x = 1000, max_x = -1000;
  for (const EdgePoint& e : points) {
    min_x = std::min<int>(min_x, e.x);
    max_x = std::max<int>(max_x, e.x);
  }
  EXPECT_LE(std::abs(min_x + max_x), 1);
  // The T-pose span is 1.80 m fingertip to fingertip: 144 px at 80 px/m.
  EXPECT_NEAR(max_x - min_x, 1.80 * renderer_.options().pixels_per_metre, 3.0);
}

TEST_F(ExemplarRendererTest, TorsoSideEdgesHaveHorizontalGradientBins) {
  const int bins = renderer_.options().orientation_bins;
  const double ppm = renderer_.options().pixels_per_metre;
  const std::vector<EdgePoint> points = renderer_.Render(sq::UpperBodyPose::Canonical());
  // Below the T-pose arms and above the torso bottom, the outline is the
  // torso's lateral faces at |x| = a1 (0.16 m).
  int n = 0;
  for (const EdgePoint& e : points) {
    if (e.y < 2 || e.y > 12) continue;
    ++n;
    EXPECT_NEAR(std::abs(e.x), 0.16 * ppm, 2.0);
    EXPECT_TRUE(e.bin == 0 || e.bin == bins - 1) << "bin " << int(e.bin) << " at (" << e.x << ", " << e.y << ")";
  }
  EXPECT_GE(n, 2 * 10);
  // The lateral forearms: their upper and lower edges have vertical
  // gradients, angle pi/2, on the border of bins bins/2 - 1 and bins/2.
  int arm = 0, arm_vertical = 0;
  for (const EdgePoint& e : points) {
    if (std::abs(e.x) < 0.45 * ppm || std::abs(e.x) > 0.6 * ppm) continue;
    ++arm;
    arm_vertical += e.bin == bins / 2 || e.bin == bins / 2 - 1;
  }
  EXPECT_GE(arm, 20);
  EXPECT_GE(arm_vertical, 0.9 * arm);
}

TEST_F(ExemplarRendererTest, ConcurrentRendersAgree) {
  const sq::UpperBodyPose pose = AsymmetricPose(60);
  const std::vector<EdgePoint> expected = renderer_.Render(pose);
  std::vector<std::vector<EdgePoint>> out(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < 5; ++i) out[t] = renderer_.Render(i % 2 ? pose : sq::UpperBodyPose::Canonical());
      out[t] = renderer_.Render(pose);
    });
  }
  for (auto& th : threads) th.join();
  for (const auto& o : out) EXPECT_EQ(o, expected);
}

TEST_F(ExemplarRendererTest, RenderTime) {
  std::mt19937 rng(mvpose::testing::TestSeed());
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<sq::UpperBodyPose> poses;
  for (int i = 0; i < 200; ++i) {
    sq::UpperBodyPose p = sq::UpperBodyPose::Canonical();
    p[pi::kTorsoPsi] = (u(rng) * 360 - 180) * kDeg;
    for (int side = 0; side < 2; ++side) {
      const int o = side ? pi::kRightShoulderPhi : pi::kLeftShoulderPhi;
      p[o] = (-45 + 189 * u(rng)) * kDeg;
      p[o + 1] = (15 + 133 * u(rng)) * kDeg;
      p[o + 2] = (-80 + 180 * u(rng)) * kDeg;
      p[o + 3] = 140 * u(rng) * kDeg;
    }
    poses.push_back(p);
  }
  std::size_t total_points = 0;
  const auto start = std::chrono::steady_clock::now();
  for (const auto& p : poses) total_points += renderer_.Render(p).size();
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "Render: " << 1e3 * s / poses.size() << " ms per exemplar (one thread), "
            << total_points / poses.size() << " points on average" << std::endl;
  cv::Point o;
  const auto start2 = std::chrono::steady_clock::now();
  for (const auto& p : poses) total_points += renderer_.Silhouette(p, &o).rows;
  const double s2 = std::chrono::duration<double>(std::chrono::steady_clock::now() - start2).count();
  std::cout << "Silhouette: " << 1e3 * s2 / poses.size() << " ms per exemplar (one thread)" << std::endl;
  EXPECT_GT(total_points, 0u);
}

TEST(ExemplarEmbedding, YawMapsTheExemplarViewOntoTheRay) {
  const Eigen::Vector3d rays[] = {{1, 0, -0.3}, {0, 1, 0}, {-2, -1, 0.5}, {0.3, -0.9, -0.2}};
  for (const Eigen::Vector3d& ray : rays) {
    const double yaw = ExemplarYaw(ray);
    const Eigen::Vector3d minus_x = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::Vector3d(-1, 0, 0);
    const Eigen::Vector3d ground(ray.x(), ray.y(), 0);
    EXPECT_THAT(minus_x, EigenNear(ground.normalized(), 1e-12));
  }
  EXPECT_THROW(ExemplarYaw(Eigen::Vector3d(0, 0, -1)), std::invalid_argument);
  // A camera on the +x side looking along -x sees the exemplar view: yaw 0.
  EXPECT_NEAR(ExemplarYaw(Eigen::Vector3d(-1, 0, -0.2)), 0.0, 1e-15);
}

TEST(ExemplarEmbedding, RoundTripAndRigidBodyRotation) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::mt19937 rng(mvpose::testing::TestSeed());
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 50; ++trial) {
    sq::UpperBodyPose pe = AsymmetricPose(180 * u(rng));
    pe[pi::kTorsoPhi] = (82.5 + 7.5 * u(rng)) * kDeg;
    pe[pi::kTorsoTheta] = (90 + 10 * u(rng)) * kDeg;
    const Eigen::Vector3d ray(u(rng), u(rng), -0.3 + 0.2 * u(rng));
    const Eigen::Vector3d position(3 * u(rng), 3 * u(rng), 1.2);
    const sq::UpperBodyPose pw = ExemplarPoseToWorld(pe, ray, position);
    EXPECT_THAT(pw.position(), EigenNear(position, 0.0));
    // Every body point moves rigidly: Rz(yaw) about the torso centre, then the translation.
    const Eigen::Matrix3d Rz = Eigen::AngleAxisd(ExemplarYaw(ray), Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const sq::PosedBody be = sq::PoseBody(shape, pe);
    const sq::PosedBody bw = sq::PoseBody(shape, pw);
    for (int j = 0; j < sq::kNumJoints; ++j) {
      if (j >= static_cast<int>(sq::Joint::kLeftHip)) break;  // legs are not part of the upper body
      EXPECT_THAT(bw.joints[j], EigenNear((Rz * be.joints[j] + position).eval(), 1e-12));
    }
    for (int l = 0; l < sq::kNumLocations; ++l) {
      EXPECT_THAT(bw.locations[l], EigenNear((Rz * be.locations[l] + position).eval(), 1e-12));
    }
    // Head and arm angles are relative to the torso and do not change.
    EXPECT_THAT(pw.vector().tail<11>(), EigenNear(pe.vector().tail<11>(), 0.0));
    const sq::UpperBodyPose back = WorldPoseToExemplar(pw, ray);
    EXPECT_THAT(back.position(), EigenNear(Eigen::Vector3d::Zero(), 0.0));
    EXPECT_NEAR(back.torso_phi(), pe.torso_phi(), 1e-12);
    EXPECT_NEAR(back.torso_theta(), pe.torso_theta(), 1e-12);
    EXPECT_NEAR(sq::WrapAngle(back.torso_psi() - pe.torso_psi()), 0.0, 1e-12);
  }
}

TEST(ExemplarEmbedding, UprightTorsoHeadingIsPsiPlusYaw) {
  for (double psi : {-170.0, -45.0, 0.0, 30.0, 135.0}) {
    for (const Eigen::Vector3d& ray : {Eigen::Vector3d(1, 0.5, -0.2), Eigen::Vector3d(-0.2, -1, 0.1)}) {
      const sq::UpperBodyPose pe = AsymmetricPose(psi);
      const sq::UpperBodyPose pw = ExemplarPoseToWorld(pe, ray, Eigen::Vector3d(1, 2, 1));
      EXPECT_NEAR(pw.torso_phi(), 90 * kDeg, 1e-12);
      EXPECT_NEAR(pw.torso_theta(), 90 * kDeg, 1e-12);
      EXPECT_NEAR(sq::WrapAngle(pw.torso_psi() - (psi * kDeg + ExemplarYaw(ray))), 0.0, 1e-12);
    }
  }
}

// A level pinhole camera sees an off-axis subject at camera height. Its
// perspective silhouette should match the orthographic exemplar (at the same
// scale, elevation 0) when the pose is embedded with the ray-based yaw, not
// with the optical-axis yaw: this fixes the sign of psi_corr (method/mvpose.md (M2)).
TEST(ExemplarEmbedding, RayBasedYawMatchesAnOffAxisPerspectiveRender) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const double f = 800, distance = 10.0;
  Eigen::Matrix3d K;
  K << f, 0, 600, 0, f, 400, 0, 0, 1;
  const Eigen::Vector3d centre(0, 0, 1.2);
  // The camera looks along world +x (right = -y, down = -z).
  Eigen::Matrix3d R;
  R << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  const sq::Camera camera("cam", 1200, 800, K, R, centre);
  const sq::Raycaster raycaster(shape);
  auto scene = raycaster.NewScene();
  const sq::View view = sq::View::Perspective(camera);

  for (double alpha_deg : {-22.0, 22.0}) {
    const double alpha = alpha_deg * kDeg;
    const Eigen::Vector3d position = centre + distance * Eigen::Vector3d(std::cos(alpha), std::sin(alpha), 0);
    const Eigen::Vector3d ray = position - centre;
    // Local scale at the subject: vertical f / depth; horizontal (across the
    // ray) larger by 1 / cos(alpha).
    ExemplarViewOptions vo;
    vo.elevation_deg = 0;
    vo.pixels_per_metre = f / (distance * std::cos(alpha));
    const ExemplarRenderer renderer(shape, vo);
    for (double psi_t : {0.0, 40.0, -70.0}) {
      const sq::UpperBodyPose pe = AsymmetricPose(psi_t);
      cv::Point origin;
      cv::Mat1b exemplar = renderer.Silhouette(pe, &origin);
      // Stretch horizontally about the origin by 1 / cos(alpha).
      cv::Mat affine = (cv::Mat_<double>(2, 3) << 1 / std::cos(alpha), 0, origin.x * (1 - 1 / std::cos(alpha)), 0, 1, 0);
      cv::warpAffine(exemplar, exemplar, affine, exemplar.size(), cv::INTER_NEAREST);

      auto render = [&](double yaw_offset) {
        sq::UpperBodyPose pw = ExemplarPoseToWorld(pe, ray, position);
        pw[pi::kTorsoPsi] += yaw_offset;
        scene->SetPose(sq::PoseBody(shape, pw));
        const sq::RoiImage<std::uint8_t> sil = scene->Silhouette(view, scene->BoundingRect(view));
        const Eigen::Vector2d c = camera.Project(position);
        const int cx = static_cast<int>(std::lround(c.x())), cy = static_cast<int>(std::lround(c.y()));
        cv::Mat1b out = cv::Mat1b::zeros(exemplar.size());
        for (int y = sil.roi.y; y < sil.roi.y_end(); ++y) {
          for (int x = sil.roi.x; x < sil.roi.x_end(); ++x) {
            const int ex = x - cx + origin.x, ey = y - cy + origin.y;
            if (sil.at(x, y) && ex >= 0 && ey >= 0 && ex < out.cols && ey < out.rows) out(ey, ex) = 255;
          }
        }
        return out;
      };
      // psi_corr: from the ground-projected optical axis to the ground-projected ray.
      const double psi_corr = ExemplarYaw(ray) - ExemplarYaw(camera.OpticalAxis());
      EXPECT_NEAR(sq::WrapAngle(psi_corr), alpha, 1e-12);
      const double iou_ray = IoU(exemplar, render(0.0));
      const double iou_axis = IoU(exemplar, render(-psi_corr));
      const double iou_wrong_sign = IoU(exemplar, render(-2 * psi_corr));
      std::cout << "alpha " << alpha_deg << " psi_t " << psi_t << ": IoU ray " << iou_ray << ", axis "
                << iou_axis << ", opposite psi_corr " << iou_wrong_sign << std::endl;
      EXPECT_GT(iou_ray, 0.9);
      EXPECT_GT(iou_ray, iou_axis + 0.03);
      EXPECT_GT(iou_axis, iou_wrong_sign);
    }
  }
}

}  // namespace
}  // namespace mvpose::exemplar
