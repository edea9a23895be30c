// Tests of the overlays and the line plot (overlay.h, plot.h): the model
// outline drawn for a ground-truth pose lies on the scene's true
// foreground, the plot's threshold and data land on the rows of their
// values, RenderOverlays writes one PNG per frame and the error plot, and
// estimates of frames the dataset lacks are reported, not fatal.
#include "mvpose/overlay.h"

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mvpose/dataset.h"
#include "mvpose/plot.h"
#include "mvpose/sq/raycaster.h"
#include "mvpose/synth.h"

namespace mvpose {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

fs::path TempDir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("mvpose_overlay_test_" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// One tiny synthetic scene shared by the tests: 2 frames at 160 x 120.
class OverlayTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SynthOptions o;
    o.out_dir = TempDir("scene");
    o.frames = 2;
    o.width = 160;
    o.height = 120;
    o.overwrite = true;
    GenerateScene(o);
    dir_ = new fs::path(o.out_dir);
  }
  static void TearDownTestSuite() {
    fs::remove_all(dir_->parent_path());
    delete dir_;
  }
  static fs::path* dir_;
};
fs::path* OverlayTest::dir_ = nullptr;

// Pixels of exactly `colour`.
cv::Mat ColourMask(const cv::Mat& img, const cv::Scalar& colour) {
  cv::Mat mask;
  cv::inRange(img, colour, colour, mask);
  return mask;
}

TEST_F(OverlayTest, GroundTruthOutlineLiesOnTheTrueForeground) {
  const Dataset ds = Dataset::Open(*dir_);
  ASSERT_TRUE(ds.HasMasks());
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  ASSERT_EQ(gt.size(), 2u);
  const auto shape = ds.LoadSubjectShape(ds.info().subjects.at(0).id);
  ASSERT_TRUE(shape.has_value());
  const sq::Raycaster raycaster(*shape);
  const cv::Scalar colour = OverlayColour(OverlaySource::kGroundTruth);
  int views_with_outline = 0;
  for (const FrameRecord& rec : gt) {
    ASSERT_EQ(rec.people.size(), 1u);
    for (int c = 0; c < ds.NumCameras(); ++c) {
      const sq::Camera& cam = ds.calibration().cameras[c];
      // The outline is the model's (superquadric) silhouette boundary; the
      // mask is the subject's displaced, clothed surface. They differ by
      // the surface deviation (a few cm, ~1-2 px at this size), so the
      // mask is grown by 3 px.
      cv::Mat mask = ds.LoadMask(c, rec.frame), grown;
      cv::dilate(mask, grown, cv::getStructuringElement(cv::MORPH_ELLIPSE, {7, 7}));
      if (cv::countNonZero(mask) < 50) continue;  // subject (almost) out of view

      cv::Mat img(cam.height(), cam.width(), CV_8UC3, cv::Scalar(0, 0, 0));
      DrawPersonOverlay(&img, cam, raycaster, rec.people[0], OverlaySource::kGroundTruth);
      const cv::Mat drawn = ColourMask(img, colour);
      const int n = cv::countNonZero(drawn);
      ASSERT_GT(n, 20) << "camera " << c << " frame " << rec.frame;
      cv::Mat outside;
      cv::bitwise_and(drawn, ~grown, outside);
      EXPECT_LT(cv::countNonZero(outside), 0.05 * n) << "camera " << c << " frame " << rec.frame;
      ++views_with_outline;

      // The same pose 1.4 m away (diagonally, so that it moves across the
      // image in every camera) does not fit the mask: the check above can
      // fail.
      PersonRecord moved = rec.people[0];
      const Eigen::Vector3d shift(1.0, 1.0, 0);
      moved.full_pose.set_position(moved.full_pose.position() + shift);
      for (auto& l : moved.locations) l += shift;
      cv::Mat img2(cam.height(), cam.width(), CV_8UC3, cv::Scalar(0, 0, 0));
      DrawPersonOverlay(&img2, cam, raycaster, moved, OverlaySource::kGroundTruth);
      const cv::Mat drawn2 = ColourMask(img2, colour);
      if (cv::countNonZero(drawn2) < 20) continue;  // moved out of view
      cv::bitwise_and(drawn2, ~grown, outside);
      EXPECT_GT(cv::countNonZero(outside), 0.5 * cv::countNonZero(drawn2)) << "camera " << c;
    }
  }
  EXPECT_GE(views_with_outline, 2);
}

TEST_F(OverlayTest, DrawRejectsAnImageOfTheWrongSize) {
  const Dataset ds = Dataset::Open(*dir_);
  const sq::Raycaster raycaster(sq::BodyShape::Generic());
  cv::Mat img(10, 10, CV_8UC3);
  EXPECT_THROW(DrawPersonOverlay(&img, ds.calibration().cameras[0], raycaster, ds.LoadGroundTruth()[0].people[0],
                                 OverlaySource::kEstimate),
               std::invalid_argument);
}

TEST(PlotTest, ThresholdAndDataLandOnTheRowsOfTheirValues) {
  PlotSeries s;
  s.label = "constant";
  s.colour = cv::Scalar(200, 0, 0);
  s.markers = false;
  for (int i = 0; i <= 20; ++i) {
    s.x.push_back(i);
    s.y.push_back(5.0);
  }
  PlotOptions o;
  o.width = 640;
  o.height = 300;
  o.y_min = 0;
  o.y_max = 20;
  o.threshold = 10;
  o.threshold_colour = cv::Scalar(0, 0, 255);
  const cv::Mat img = DrawLinePlot({s}, o);
  ASSERT_EQ(img.cols, 640);
  ASSERT_EQ(img.rows, 300);
  const PlotAxes axes = ComputePlotAxes({s}, o);
  ASSERT_GT(axes.area.height, 100);
  // The row holding most pixels of a colour, inside the plot area.
  auto busiest_row = [&](const cv::Scalar& colour) {
    const cv::Mat m = ColourMask(img(axes.area), colour);
    int best = -1, best_n = 0;
    for (int r = 0; r < m.rows; ++r) {
      const int n = cv::countNonZero(m.row(r));
      if (n > best_n) best = r, best_n = n;
    }
    return std::pair<int, int>(axes.area.y + best, best_n);
  };
  // y = 10 is half way, y = 5 three quarters of the way down the area.
  const auto [t_row, t_n] = busiest_row(o.threshold_colour);
  EXPECT_NEAR(t_row, axes.area.y + 0.5 * (axes.area.height - 1), 0.5);
  EXPECT_GT(t_n, axes.area.width / 3);  // dashed, but across the plot
  const auto [d_row, d_n] = busiest_row(s.colour);
  EXPECT_NEAR(d_row, axes.area.y + 0.75 * (axes.area.height - 1), 1.0);
  EXPECT_GT(d_n, axes.area.width / 2);
}

TEST(PlotTest, LegendMovesIntoThePlotWhenTheTitleLeavesNoRoom) {
  // Series without finite values: their colours appear only in the legend.
  const cv::Scalar colours[] = {{200, 0, 0}, {0, 160, 0}, {0, 0, 200}};
  std::vector<PlotSeries> series;
  for (int k = 0; k < 3; ++k) {
    PlotSeries s;
    s.label = "a fairly long series label " + std::to_string(k);
    s.colour = colours[k];
    s.x = {0, 1};
    s.y = {std::nan(""), std::nan("")};
    series.push_back(s);
  }
  PlotOptions o;
  o.width = 900;
  o.x_min = 0;
  o.x_max = 1;
  o.y_min = 0;
  o.y_max = 1;
  const PlotAxes axes = ComputePlotAxes(series, o);
  const cv::Rect above(0, 0, o.width, axes.area.y), inside = axes.area;
  for (const bool long_title : {false, true}) {
    SCOPED_TRACE(long_title ? "long title" : "short title");
    o.title = long_title ? "a title long enough to reach far into the right half of the image, over the legend" : "t";
    const cv::Mat img = DrawLinePlot(series, o);
    for (const cv::Scalar& c : colours) {
      const int n_above = cv::countNonZero(ColourMask(img(above), c));
      const int n_inside = cv::countNonZero(ColourMask(img(inside), c));
      if (long_title) {
        EXPECT_EQ(n_above, 0);
        EXPECT_GT(n_inside, 10);
      } else {
        EXPECT_GT(n_above, 10);
        EXPECT_EQ(n_inside, 0);
      }
    }
  }
}

TEST(PlotTest, RejectsBadInput) {
  PlotSeries s;
  s.x = {1, 2, 3};
  s.y = {1, 2};
  EXPECT_THROW(DrawLinePlot({s}, PlotOptions{}), std::invalid_argument);
  PlotOptions tiny;
  tiny.width = 20;
  EXPECT_THROW(DrawLinePlot({}, tiny), std::invalid_argument);
  EXPECT_THROW(WriteImageFile(TempDir("plot") / "x.gif", cv::Mat(10, 10, CV_8UC3)), std::runtime_error);
}

TEST_F(OverlayTest, RenderOverlaysWritesFramesAndTheErrorPlot) {
  const Dataset ds = Dataset::Open(*dir_);
  // Estimates: the ground truth moved 5 cm, so every location is off by
  // exactly 5 cm; plus a frame the dataset does not have.
  std::vector<FrameRecord> est = ds.LoadGroundTruth();
  const Eigen::Vector3d shift(0.03, 0.04, 0);
  for (FrameRecord& f : est) {
    for (PersonRecord& p : f.people) {
      p.full_pose.set_position(p.full_pose.position() + shift);
      p.position += shift;
      for (auto& l : p.locations) l += shift;
    }
  }
  FrameRecord stray = est[0];
  stray.frame = 999;
  est.push_back(stray);

  RenderOptions o;
  o.out_dir = TempDir("render");
  o.video = true;
  const RenderSummary r = RenderOverlays(ds, est, o);
  EXPECT_EQ(r.frames_rendered, 2);
  EXPECT_EQ(r.pngs_written, 2);
  for (int f = 0; f < 2; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "frame_%06d.png", ds.info().first_frame + f);
    const cv::Mat img = cv::imread((o.out_dir / name).string());
    ASSERT_FALSE(img.empty()) << name;
    EXPECT_GE(img.cols, ds.NumCameras() * 160);
    EXPECT_GT(img.rows, 120);
    // Both sources drawn.
    EXPECT_GT(cv::countNonZero(ColourMask(img, OverlayColour(OverlaySource::kGroundTruth))), 20);
    EXPECT_GT(cv::countNonZero(ColourMask(img, OverlayColour(OverlaySource::kEstimate))), 20);
  }
  EXPECT_TRUE(r.error_plot_written);
  const cv::Mat plot = cv::imread((o.out_dir / "error.png").string());
  EXPECT_FALSE(plot.empty());
  EXPECT_NEAR(r.mean_error_cm, 5.0, 1e-6);
  ASSERT_FALSE(r.notes.empty());
  bool mentioned = false;
  for (const std::string& n : r.notes) mentioned |= n.find("999") != std::string::npos;
  EXPECT_TRUE(mentioned) << r.ToString();
  // A video is optional (OpenCV may lack an encoder) but then noted.
  EXPECT_TRUE(r.video_written || r.ToString().find("video") != std::string::npos);
}

TEST_F(OverlayTest, EstimatesOnlyOutsideTheDatasetAreReported) {
  const Dataset ds = Dataset::Open(*dir_);
  FrameRecord stray = ds.LoadGroundTruth()[0];
  stray.frame = 5000;
  RenderOptions o;
  o.out_dir = TempDir("stray");
  const RenderSummary r = RenderOverlays(ds, {stray}, o);
  EXPECT_EQ(r.frames_rendered, 2);
  EXPECT_FALSE(r.error_plot_written);
  EXPECT_FALSE(fs::exists(o.out_dir / "error.png"));
  EXPECT_THAT(r.ToString(), HasSubstr("5000"));
  EXPECT_THAT(r.ToString(), HasSubstr("not in the dataset"));
}

TEST_F(OverlayTest, RangeOutsideTheDatasetThrows) {
  const Dataset ds = Dataset::Open(*dir_);
  RenderOptions o;
  o.out_dir = TempDir("range");
  o.first_frame = 0;
  o.last_frame = 50;
  try {
    RenderOverlays(ds, {}, o);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("outside the dataset"));
  }
  o.last_frame.reset();
  o.frame_step = 0;
  EXPECT_THROW(RenderOverlays(ds, {}, o), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose
