// The pre-processing stage (mvpose/preprocess.h): image scale, scaled
// crops, and the whole stage on synthetic scenes with ground truth.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/dataset.h"
#include "mvpose/preprocess.h"
#include "mvpose/sq/camera.h"
#include "mvpose/synth.h"
#include "test_utils.h"

namespace mvpose {
namespace {

sq::Camera TiltedPinhole(double fx, double fy, const sq::Distortion& d = {}) {
  // Camera at 3 m height, 7 m from the origin, looking 20 degrees down.
  const double tilt = 20.0 * M_PI / 180.0;
  const Eigen::Vector3d z(std::cos(tilt), 0, -std::sin(tilt));
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R << x.transpose(), y.transpose(), z.transpose();
  Eigen::Matrix3d K;
  K << fx, 0, 330, 0, fy, 235, 0, 0, 1;
  return sq::Camera("c", 640, 480, K, R, Eigen::Vector3d(-7, 0, 3), d);
}

TEST(Scale, PixelsPerMetreIsFocalOverDepthForAPinhole) {
  const sq::Camera cam = TiltedPinhole(800, 820);
  for (const Eigen::Vector3d& X : {Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(0.8, -1.1, 1.0),
                                   Eigen::Vector3d(-2, 1.5, 0.3)}) {
    const double expected = std::sqrt(800.0 * 820.0) / cam.Depth(X);
    EXPECT_NEAR(PixelsPerMetre(cam, X), expected, 1e-9 * expected);
  }
}

TEST(Scale, PixelsPerMetreWithDistortionMatchesFiniteDifferences) {
  const sq::Camera cam = TiltedPinhole(800, 820, sq::Distortion{-0.3, 0.1, 0.002, -0.001});
  const Eigen::Vector3d X(0.9, 1.6, 1.2);  // off axis, where the distortion matters
  const Eigen::Vector3d ex = cam.R().row(0).transpose(), ey = cam.R().row(1).transpose();
  const double h = 1e-5;
  const Eigen::Vector2d du = (cam.Project(X + h * ex) - cam.Project(X - h * ex)) / (2 * h);
  const Eigen::Vector2d dv = (cam.Project(X + h * ey) - cam.Project(X - h * ey)) / (2 * h);
  const double numeric = std::sqrt(std::abs(du.x() * dv.y() - du.y() * dv.x()));
  EXPECT_NEAR(PixelsPerMetre(cam, X), numeric, 1e-5 * numeric);
  // The distortion (k1 < 0) shrinks the image off axis.
  EXPECT_LT(PixelsPerMetre(cam, X), std::sqrt(800.0 * 820.0) / cam.Depth(X));
}

TEST(Scale, ImageScaleIsTheExemplarRatioAtTorsoHeightClamped) {
  const sq::Camera a = TiltedPinhole(800, 820);
  PreprocessOptions o;
  o.exemplar_pixels_per_metre = 70.0;
  Preprocessor pre({a, TiltedPinhole(600, 600)}, o);
  const Eigen::Vector3d foot(0.5, -0.4, 0.0);
  const double depth = a.Depth(foot + Eigen::Vector3d(0, 0, 1.0));
  EXPECT_NEAR(pre.ImageScale(0, foot), 70.0 * depth / std::sqrt(800.0 * 820.0), 1e-12);
  // Right under the camera's nose the ratio is tiny: clamped to min_scale.
  EXPECT_EQ(pre.ImageScale(0, Eigen::Vector3d(-6.8, 0, 2.0)), o.min_scale);
}

// ---------------------------------------------------------------------------

TEST(Crop, ScaledPixelIsScaleTimesOriginalPixel) {
  // A linear grey ramp: bilinear interpolation and the symmetric
  // anti-alias filter reproduce it exactly (up to rounding), so every crop
  // pixel must equal the ramp at (scaled_roi.tl() + (i, j)) / scale.
  cv::Mat image(480, 640, CV_8UC3);
  auto ramp = [](double x, double y) { return 20.0 + 0.2 * x + 0.15 * y; };
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      const auto g = cv::saturate_cast<std::uint8_t>(ramp(x, y));
      image.at<cv::Vec3b>(y, x) = cv::Vec3b(g, g, g);
    }
  cv::Mat mask = cv::Mat::zeros(480, 640, CV_8UC1);
  cv::rectangle(mask, cv::Rect(250, 150, 60, 140), cv::Scalar(255), cv::FILLED);
  const cv::Rect roi(230, 130, 100, 180);
  for (double s : {0.55, 1.0, 1.7}) {
    const ViewCrop c = MakeScaledCrop(image, mask, roi, s, /*keep_colour=*/true);
    ASSERT_TRUE(c.visible);
    EXPECT_EQ(c.scaled_roi.x, static_cast<int>(std::floor(s * 230)));
    EXPECT_EQ(c.scaled_roi.y, static_cast<int>(std::floor(s * 130)));
    EXPECT_EQ(c.scaled_roi.br().x, static_cast<int>(std::ceil(s * 330)));
    EXPECT_EQ(c.scaled_roi.br().y, static_cast<int>(std::ceil(s * 310)));
    ASSERT_EQ(c.grey.size(), c.scaled_roi.size());
    ASSERT_EQ(c.mask.size(), c.scaled_roi.size());
    ASSERT_EQ(c.colour.size(), c.scaled_roi.size());
    EXPECT_EQ(c.grey.type(), CV_8UC1);
    EXPECT_EQ(c.colour.type(), CV_8UC3);
    double max_err = 0;
    for (int j = 0; j < c.grey.rows; ++j)
      for (int i = 0; i < c.grey.cols; ++i) {
        const double x = (c.scaled_roi.x + i) / s, y = (c.scaled_roi.y + j) / s;
        max_err = std::max(max_err, std::abs(c.grey.at<std::uint8_t>(j, i) - ramp(x, y)));
      }
    // 0.5 for the image's own rounding, 0.5 for the crop's, a little for
    // the fixed-point interpolation weights.
    EXPECT_LT(max_err, 1.2) << "scale " << s;
    // The mask's rectangle maps to [s x0, s x1) within a pixel.
    cv::Rect mbox = cv::boundingRect(c.mask);
    mbox += c.scaled_roi.tl();
    EXPECT_NEAR(mbox.x, s * 250, 1.0);
    EXPECT_NEAR(mbox.br().x, s * 310, 1.5);
    EXPECT_NEAR(mbox.y, s * 150, 1.0);
    EXPECT_NEAR(mbox.br().y, s * 290, 1.5);
  }
  EXPECT_FALSE(MakeScaledCrop(image, mask, cv::Rect(700, 10, 20, 20), 1.0, false).visible);
  EXPECT_THROW(MakeScaledCrop(image, mask, roi, 0.0, false), std::invalid_argument);
}

// ---------------------------------------------------------------------------
// Synthetic scenes.

struct SceneResult {
  int frames = 0;
  std::vector<int> blob_counts;
  std::vector<double> foot_errors;      // per frame, nearest blob to subject 0
  std::vector<double> ious;             // per frame and view, subject 0
  PreprocessTimings mean;
};

// The true mask of the part of the subject above `height`: true-mask pixels
// whose ray meets the vertical plane through the true torso centre, facing
// the camera, at least `height` above the ground. A person's depth extent
// about that plane (+-0.15 m) moves the cut line by a few pixels only.
cv::Mat TrueMaskAbove(const cv::Mat& mask, const sq::Camera& cam, const Eigen::Vector3d& torso, double height) {
  Eigen::Vector3d n = cam.OpticalAxis();
  n.z() = 0;
  n.normalize();
  cv::Mat out = mask.clone();
  for (int y = 0; y < mask.rows; ++y)
    for (int x = 0; x < mask.cols; ++x) {
      if (!mask.at<std::uint8_t>(y, x)) continue;
      const Eigen::Vector3d d = cam.PixelRayDirection(Eigen::Vector2d(x, y));
      const double t = n.dot(torso - cam.center()) / n.dot(d);
      if ((cam.center() + t * d).z() < height) out.at<std::uint8_t>(y, x) = 0;
    }
  return out;
}

SceneResult RunScene(const Dataset& ds, const PreprocessOptions& options, int settle) {
  Preprocessor pre(ds.calibration().cameras, options);
  const int first = ds.info().first_frame, n = ds.info().num_frames;
  auto load = [&](int f) {
    std::vector<cv::Mat> images;
    for (int c = 0; c < ds.NumCameras(); ++c) images.push_back(ds.LoadImage(c, f));
    return images;
  };
  pre.Bootstrap(load, first, n);
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  SceneResult r;
  for (int f = first; f < first + n; ++f) {
    const FramePreprocessing fp = pre.Process(f, load(f));
    r.blob_counts.push_back(static_cast<int>(fp.blobs.size()));
    r.mean.background += fp.seconds.background / n;
    r.mean.carving += fp.seconds.carving / n;
    r.mean.blobs += fp.seconds.blobs / n;
    r.mean.reprojection += fp.seconds.reprojection / n;
    r.mean.crops += fp.seconds.crops / n;
    r.mean.total += fp.seconds.total / n;
    if (f - first < settle || fp.blobs.empty()) continue;
    const PersonRecord& person = gt.at(f - first).people.at(0);
    const Eigen::Vector3d torso = person.LocationOf(sq::Location::kTorsoCentre);
    const PersonBlob* best = nullptr;
    double err = 1e9;
    for (const PersonBlob& b : fp.blobs) {
      const double e = (b.foot_point - Eigen::Vector3d(torso.x(), torso.y(), 0)).norm();
      if (e < err) {
        err = e;
        best = &b;
      }
    }
    r.foot_errors.push_back(err);
    if (ds.info().subjects.size() > 1) continue;  // the masks hold both subjects
    for (int c = 0; c < ds.NumCameras(); ++c) {
      const cv::Mat truth = TrueMaskAbove(ds.LoadMask(c, f), ds.calibration().cameras[c], torso,
                                          options.blobs.torso_cut_height);
      const double u = cv::countNonZero(truth | best->masks[c]);
      r.ious.push_back(u > 0 ? cv::countNonZero(truth & best->masks[c]) / u : 0.0);
    }
  }
  r.frames = n;
  return r;
}

// Our carving (voxel centres, all views) gives person hulls of 1500-4000
// voxels on this rig (0.1-0.27 m^3), below the reference N_VoxelThresh of
// 5000, which is tuned to the reference's own carving: the scene tests use
// 1000.
PreprocessOptions SceneOptions() {
  PreprocessOptions o;
  o.blobs.min_voxels = 1000;
  return o;
}

class SceneTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { dir_ = std::make_unique<TempRoot>(); }
  static void TearDownTestSuite() { dir_.reset(); }

  struct TempRoot {
    std::filesystem::path path = std::filesystem::temp_directory_path() /
                                 ("mvpose_preprocess_scenes_" + std::to_string(::getpid()));
    TempRoot() { std::filesystem::create_directories(path); }
    ~TempRoot() {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  };

  static Dataset Scene(int people, int width, int height, int frames, double fps = 2.0) {
    SynthOptions o;
    o.out_dir = dir_->path / ("p" + std::to_string(people) + "_" + std::to_string(width) + "_" + std::to_string(fps));
    o.frames = frames;
    o.cameras = "reference";
    o.width = width;
    o.height = height;
    o.clutter = 1;
    o.people = people;
    o.seed = 1;
    o.threads = 2;
    o.fps = fps;
    if (!std::filesystem::exists(o.out_dir / "dataset.json")) GenerateScene(o);
    return Dataset::Open(o.out_dir);
  }

  static inline std::unique_ptr<TempRoot> dir_;
};

void Print(const char* what, const SceneResult& r) {
  std::vector<double> e = r.foot_errors, iou = r.ious;
  std::sort(e.begin(), e.end());
  std::sort(iou.begin(), iou.end());
  std::printf("[ %s ] foot error median %.3f max %.3f m; IoU min %.3f median %.3f; per frame: "
              "background %.4f carving %.4f blobs %.4f reprojection %.4f crops %.4f s\n",
              what, e.empty() ? -1 : e[e.size() / 2], e.empty() ? -1 : e.back(), iou.empty() ? -1 : iou.front(),
              iou.empty() ? -1 : iou[iou.size() / 2], r.mean.background, r.mean.carving, r.mean.blobs,
              r.mean.reprojection, r.mean.crops);
}

TEST_F(SceneTest, OnePersonFootPointAndReprojectedMask) {
  const Dataset ds = Scene(1, 390, 290, 30);
  const SceneResult r = RunScene(ds, SceneOptions(), /*settle=*/2);
  Print("1 person, 390x290", r);
  for (int f = 0; f < r.frames; ++f) EXPECT_EQ(r.blob_counts[f], 1) << "frame " << f;
  ASSERT_EQ(r.foot_errors.size(), 28u);
  for (std::size_t i = 0; i < r.foot_errors.size(); ++i) EXPECT_LT(r.foot_errors[i], 0.10) << "frame " << i + 2;
  // IoU of the re-projected upper-body mask with the true one above 0.7 m.
  // At this size the upper body is ~ 20 px wide: the cube splats add half
  // a voxel (~1.5 px) on each side, the three-view hull fills the
  // concavities between arms and torso, and a part that the background
  // model misses in one view is carved away in all. Bounds: median 0.6,
  // every view of every frame 0.3.
  std::vector<double> iou = r.ious;
  ASSERT_FALSE(iou.empty());
  std::sort(iou.begin(), iou.end());
  EXPECT_GT(iou[iou.size() / 2], 0.6);
  EXPECT_GT(iou.front(), 0.3);
}

TEST_F(SceneTest, TwoPeopleGiveTwoBlobs) {
  // 20 frames over 20 s. The second subject stands still for the first
  // half, so the median bootstrap holds it and it is seen from frame 11
  // on (the limit of any bootstrap from the sequence itself). At least 2 of
  // the 3 views: the second subject is partly outside one view at times.
  const Dataset ds = Scene(2, 390, 290, 20, /*fps=*/1.0);
  PreprocessOptions o = SceneOptions();
  o.carving.min_views = 2;
  o.blobs.min_voxels = 2000;
  const SceneResult r = RunScene(ds, o, /*settle=*/2);
  Print("2 people, 390x290", r);
  for (int f = 0; f < r.frames; ++f) EXPECT_GE(r.blob_counts[f], 1) << "frame " << f;
  for (int f = 12; f < r.frames; ++f) EXPECT_EQ(r.blob_counts[f], 2) << "frame " << f;
  // Subject 0 (the nearer blob): the 2-view hull is looser, so 15 cm.
  for (double e : r.foot_errors) EXPECT_LT(e, 0.15);
}

TEST_F(SceneTest, ProcessRejectsBadInput) {
  const Dataset ds = Scene(1, 390, 290, 30);
  Preprocessor pre(ds.calibration().cameras);
  std::vector<cv::Mat> images;
  for (int c = 0; c < ds.NumCameras(); ++c) images.push_back(ds.LoadImage(c, 0));
  images.pop_back();
  EXPECT_THROW(pre.Process(0, images), std::invalid_argument);
  images.push_back(cv::Mat(100, 100, CV_8UC3));
  EXPECT_THROW(pre.Process(0, images), std::invalid_argument);
  // An empty scene (nothing in front of the background) gives no blob.
  images.pop_back();
  images.push_back(ds.LoadImage(2, 0));
  const std::vector<cv::Mat> empty(3, cv::Mat::zeros(290, 390, CV_8UC1));
  const FramePreprocessing fp = pre.ProcessMasks(0, images, empty);
  EXPECT_TRUE(fp.blobs.empty());
  EXPECT_EQ(fp.occupied_voxels, 0);
}

// Mean IoU over all frames and views of the background-subtraction masks
// (Process()) with the true foreground masks.
double MeanForegroundIoU(const Dataset& ds, Preprocessor* pre) {
  double sum = 0;
  int n = 0;
  for (int f = ds.info().first_frame; f < ds.info().first_frame + ds.info().num_frames; ++f) {
    const FramePreprocessing fp = pre->Process(f, ds.LoadFrame(f));
    for (int c = 0; c < ds.NumCameras(); ++c) {
      const cv::Mat truth = ds.LoadMask(c, f);
      const double u = cv::countNonZero(truth | fp.foreground[c]);
      sum += u > 0 ? cv::countNonZero(truth & fp.foreground[c]) / u : 1.0;
      ++n;
    }
  }
  return sum / n;
}

// 40 frames at 20 fps (2 s): the subject covers most of its pixels in most
// frames, so the median of the sequence holds much of it and the model
// learns it as background; plates of the empty scene do not depend on how
// the subject moves.
TEST_F(SceneTest, PlatesBeatTheSequenceBootstrapForASubjectThatBarelyMoves) {
  const Dataset ds = Scene(1, 390, 290, 40, /*fps=*/20.0);
  ASSERT_EQ(ds.NumBackgroundFrames(), SynthOptions().background_frames);
  // The premise: the subject's torso stays within a small area.
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  const Eigen::Vector3d start = gt.front().people.at(0).LocationOf(sq::Location::kTorsoCentre);
  double travel = 0;
  for (const FrameRecord& r : gt)
    travel = std::max(travel, (r.people.at(0).LocationOf(sq::Location::kTorsoCentre) - start).head<2>().norm());
  const auto load = [&](int f) { return ds.LoadFrame(f); };
  const auto plates = [&](int k) { return ds.LoadBackgroundFrame(k); };
  const PreprocessOptions o = SceneOptions();
  Preprocessor from_sequence(ds.calibration().cameras, o);
  from_sequence.Bootstrap(load, ds.info().first_frame, ds.info().num_frames);
  const double iou_sequence = MeanForegroundIoU(ds, &from_sequence);
  Preprocessor from_plates(ds.calibration().cameras, o);
  from_plates.Bootstrap(load, ds.info().first_frame, ds.info().num_frames, plates, ds.NumBackgroundFrames());
  const double iou_plates = MeanForegroundIoU(ds, &from_plates);
  std::printf("[ plates ] torso travel %.2f m; mean foreground IoU: sequence bootstrap %.3f, plates %.3f\n",
              travel, iou_sequence, iou_plates);
  EXPECT_LT(travel, 1.0);
  EXPECT_GT(iou_plates, iou_sequence + 0.15);
  EXPECT_GT(iou_plates, 0.6);
}

TEST_F(SceneTest, BootstrapUsesPlatesOnlyWhenThereAreSome) {
  const Dataset ds = Scene(1, 390, 290, 30);
  ASSERT_GT(ds.NumBackgroundFrames(), 0);
  const auto load = [&](int f) { return ds.LoadFrame(f); };
  const auto plates = [&](int k) { return ds.LoadBackgroundFrame(k); };
  const auto& cams = ds.calibration().cameras;
  auto same = [](const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b) {
    if (a.size() != b.size() || a.empty()) return false;
    for (std::size_t v = 0; v < a.size(); ++v)
      if (cv::norm(a[v], b[v], cv::NORM_INF) != 0) return false;
    return true;
  };
  Preprocessor seq(cams), plate(cams), choose0(cams), choose(cams);
  seq.Bootstrap(load, 0, ds.info().num_frames);
  plate.BootstrapFromPlates(plates, ds.NumBackgroundFrames());
  int plate_calls = 0;
  choose0.Bootstrap(load, 0, ds.info().num_frames, [&](int k) { ++plate_calls; return plates(k); }, 0);
  EXPECT_EQ(plate_calls, 0);
  int frame_calls = 0;
  choose.Bootstrap([&](int f) { ++frame_calls; return load(f); }, 0, ds.info().num_frames, plates,
                   ds.NumBackgroundFrames());
  EXPECT_EQ(frame_calls, 0);
  EXPECT_TRUE(same(choose0.background().bootstrap_background(), seq.background().bootstrap_background()));
  EXPECT_TRUE(same(choose.background().bootstrap_background(), plate.background().bootstrap_background()));
  EXPECT_FALSE(same(plate.background().bootstrap_background(), seq.background().bootstrap_background()));
  // Plates of the wrong size are refused, naming the plate.
  Preprocessor bad(cams);
  try {
    bad.BootstrapFromPlates([&](int) { return std::vector<cv::Mat>(cams.size(), cv::Mat(10, 10, CV_8UC3)); }, 2);
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("background plate 0"), std::string::npos) << e.what();
  }
}

// The full-size reference rig (780 x 580), for the timings per stage.
TEST_F(SceneTest, DISABLED_FullSizeTiming) {
  const Dataset ds = Scene(1, 780, 580, 30);
  const SceneResult r = RunScene(ds, SceneOptions(), 2);
  Print("1 person, 780x580", r);
  // Measured: 28 of 30 frames (in 2 the hull falls apart into pieces
  // below min_voxels).
  EXPECT_GE(std::count(r.blob_counts.begin(), r.blob_counts.end(), 1), 27);
  for (double e : r.foot_errors) EXPECT_LT(e, 0.10);
}

}  // namespace
}  // namespace mvpose
