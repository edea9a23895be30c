#include "mvpose/calibration.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include "test_utils.h"

namespace mvpose {
namespace {

namespace fs = std::filesystem;
using ::mvpose::testing::EigenNear;
using ::testing::HasSubstr;

const fs::path kData = fs::path(MVPOSE_TEST_DATA_DIR) / "calibration";

using mvpose::testing::TempDir;
using mvpose::testing::ReadText;
using mvpose::testing::WriteText;

std::string Replace(std::string s, const std::string& from, const std::string& to) {
  const size_t p = s.find(from);
  EXPECT_NE(p, std::string::npos) << "test setup: \"" << from << "\" not found";
  if (p != std::string::npos) s.replace(p, from.size(), to);
  return s;
}

using mvpose::testing::RuntimeErrorOf;

// The two cameras of the golden files, written down independently of the
// readers: cam1 is rotated by 0.5 rad about y (rvec (0, 0.5, 0)) with
// t = (-1, 0.1, 0.5) m, so C = -R^T t.
Eigen::Matrix3d K0() { return (Eigen::Matrix3d() << 500, 0, 320, 0, 510, 240, 0, 0, 1).finished(); }
Eigen::Matrix3d K1() {
  return (Eigen::Matrix3d() << 600, 0.5, 330, 0, 600, 250, 0, 0, 1).finished();
}
Eigen::Matrix3d R1() {
  const double c = std::cos(0.5), s = std::sin(0.5);
  return (Eigen::Matrix3d() << c, 0, s, 0, 1, 0, -s, 0, c).finished();
}
Eigen::Vector3d C1() {
  const double c = std::cos(0.5), s = std::sin(0.5);
  return Eigen::Vector3d(c + 0.5 * s, -0.1, s - 0.5 * c);
}

void ExpectCam0(const sq::Camera& cam) {
  EXPECT_EQ(cam.width(), 640);
  EXPECT_EQ(cam.height(), 480);
  EXPECT_THAT(cam.K(), EigenNear(K0(), 1e-12));
  EXPECT_THAT(cam.R(), EigenNear(Eigen::Matrix3d::Identity(), 1e-12));
  EXPECT_THAT(cam.center(), EigenNear(Eigen::Vector3d::Zero(), 1e-12));
  EXPECT_DOUBLE_EQ(cam.distortion().k1, 0.01);
  EXPECT_DOUBLE_EQ(cam.distortion().k2, -0.02);
  EXPECT_DOUBLE_EQ(cam.distortion().p1, 0.001);
  EXPECT_DOUBLE_EQ(cam.distortion().p2, -0.0005);
}

void ExpectCam1(const sq::Camera& cam) {
  EXPECT_EQ(cam.width(), 640);
  EXPECT_EQ(cam.height(), 480);
  EXPECT_THAT(cam.K(), EigenNear(K1(), 1e-12));
  EXPECT_THAT(cam.R(), EigenNear(R1(), 1e-12));
  EXPECT_THAT(cam.center(), EigenNear(C1(), 1e-12));
  EXPECT_DOUBLE_EQ(cam.distortion().k1, 0.01);
  EXPECT_DOUBLE_EQ(cam.distortion().p2, -0.0005);
}

void ExpectSameCameras(const Calibration& a, const Calibration& b, double tol) {
  ASSERT_EQ(a.cameras.size(), b.cameras.size());
  for (size_t i = 0; i < a.cameras.size(); ++i) {
    const sq::Camera& x = a.cameras[i];
    const sq::Camera& y = b.cameras[i];
    EXPECT_EQ(x.name(), y.name());
    EXPECT_EQ(x.width(), y.width());
    EXPECT_EQ(x.height(), y.height());
    EXPECT_THAT(x.K(), EigenNear(y.K(), tol * 1000));  // pixels
    EXPECT_THAT(x.R(), EigenNear(y.R(), tol));
    EXPECT_THAT(x.center(), EigenNear(y.center(), tol));
    EXPECT_NEAR(x.distortion().k1, y.distortion().k1, tol);
    EXPECT_NEAR(x.distortion().k2, y.distortion().k2, tol);
    EXPECT_NEAR(x.distortion().p1, y.distortion().p1, tol);
    EXPECT_NEAR(x.distortion().p2, y.distortion().p2, tol);
  }
}

TEST(Calibration, GoldenJsonInMillimetres) {
  const Calibration c = ReadCalibration(kData / "calibration_mm.json");
  ASSERT_EQ(c.cameras.size(), 2u);
  EXPECT_EQ(c.cameras[0].name(), "cam0");
  EXPECT_EQ(c.cameras[1].name(), "cam1");
  ExpectCam0(c.cameras[0]);
  ExpectCam1(c.cameras[1]);  // C converted from mm to m
  EXPECT_EQ(c.IndexOf("cam1"), 1);
  EXPECT_EQ(c.IndexOf("cam7"), -1);
}

TEST(Calibration, JsonRoundTrip) {
  TempDir dir;
  Calibration c;
  c.cameras = sq::ReferenceRig(/*with_distortion=*/true);
  const fs::path path = dir.path() / "calibration.json";
  WriteCalibration(path, c);
  const Calibration back = ReadCalibration(path);
  // Exact text of every number; R passes through the constructor's polar
  // decomposition again, which moves it by at most a few ulps.
  ExpectSameCameras(c, back, 1e-15);
  for (size_t i = 0; i < c.cameras.size(); ++i) {
    EXPECT_EQ(c.cameras[i].K(), back.cameras[i].K());
    EXPECT_EQ(c.cameras[i].center(), back.cameras[i].center());
  }
  // The text parses the same through the string interface.
  ExpectSameCameras(CalibrationFromJson(CalibrationToJson(c), "text"), back, 1e-15);
}

TEST(Calibration, OpenCvSingleCameraYaml) {
  const Calibration c = ReadCalibration(kData / "opencv_cam0.yml");
  ASSERT_EQ(c.cameras.size(), 1u);
  EXPECT_EQ(c.cameras[0].name(), "cam0");  // from camera_name
  ExpectCam0(c.cameras[0]);
}

TEST(Calibration, OpenCvSingleCameraXmlRvecMillimetres) {
  const Calibration c = ReadCalibration(kData / "opencv_cam1.xml", 0.001);
  ASSERT_EQ(c.cameras.size(), 1u);
  EXPECT_EQ(c.cameras[0].name(), "opencv_cam1");  // no name in the file: its stem
  ExpectCam1(c.cameras[0]);
  // Read as metres, the centre is 1000 times farther.
  const Calibration metres = ReadCalibration(kData / "opencv_cam1.xml");
  EXPECT_THAT(metres.cameras[0].center(), EigenNear(Eigen::Vector3d(C1() * 1000), 1e-9));
}

TEST(Calibration, OpenCvPerCameraFiles) {
  CalibrationReadOptions options;
  options.units_in_metres = 0.001;  // cam0's T is zero, so this only scales cam1
  const Calibration c =
      ReadCalibrationFiles({kData / "opencv_cam0.yml", kData / "opencv_cam1.xml"}, options);
  ASSERT_EQ(c.cameras.size(), 2u);
  ExpectCam0(c.cameras[0]);
  ExpectCam1(c.cameras[1]);
  // The same file twice gives a repeated name.
  EXPECT_THAT(
      RuntimeErrorOf([&] {
        ReadCalibrationFiles({kData / "opencv_cam0.yml", kData / "opencv_cam0.yml"}, options);
      }),
      HasSubstr("camera name \"cam0\" is already used"));
}

TEST(Calibration, OpenCvMultiCameraFiles) {
  const Calibration yml = ReadCalibration(kData / "opencv_rig.yml");
  ASSERT_EQ(yml.cameras.size(), 2u);
  EXPECT_EQ(yml.cameras[0].name(), "cam0");
  EXPECT_EQ(yml.cameras[1].name(), "cam1");
  ExpectCam0(yml.cameras[0]);
  ExpectCam1(yml.cameras[1]);
  const Calibration xml = ReadCalibration(kData / "opencv_rig.xml");
  ASSERT_EQ(xml.cameras.size(), 2u);
  EXPECT_EQ(xml.cameras[0].name(), "camera_0");
  EXPECT_EQ(xml.cameras[1].name(), "camera_1");
  ExpectCam0(xml.cameras[0]);
  ExpectCam1(xml.cameras[1]);
}

TEST(Calibration, OpenCvWriteRoundTrip) {
  TempDir dir;
  Calibration c;
  c.cameras = sq::ReferenceRig(/*with_distortion=*/true);
  for (const char* name : {"rig.yml", "rig.xml"}) {
    const fs::path path = dir.path() / name;
    WriteCalibrationOpenCV(path, c, 0.001);  // T in millimetres
    EXPECT_THAT(ReadText(path), HasSubstr("camera_matrix"));
    const Calibration back = ReadCalibration(path, 0.001);
    // FileStorage prints 16 significant digits.
    ExpectSameCameras(c, back, 1e-12);
  }
}

TEST(Calibration, OpenCvBadFiles) {
  struct Case {
    const char* file;
    std::string expected;
  };
  const std::vector<Case> cases = {
      {"opencv_truncated.yml", "not a valid OpenCV FileStorage file (truncated or malformed?)"},
      {"opencv_nan.yml", "camera_matrix[4]: expected a finite number, got NaN"},
      {"opencv_k3.yml", "distortion_coefficients[4]: nonzero k3 = 0.0030000000000000001"},
      {"opencv_not_rotation.yml", "R (cam_from_world rotation)"},
      {"opencv_no_size.yml", "image_width: missing, and no image size was given"},
      {"opencv_bad_shape.xml", "K: expected a 3x3 matrix, got 2x3"},
  };
  for (const Case& c : cases) {
    const std::string msg = RuntimeErrorOf([&] { ReadCalibration(kData / c.file); });
    EXPECT_THAT(msg, HasSubstr(c.expected)) << c.file;
    EXPECT_THAT(msg, HasSubstr(c.file)) << c.file;
  }
  EXPECT_THAT(RuntimeErrorOf([] { ReadCalibration(kData / "missing.yml"); }),
              HasSubstr("missing.yml: calibration file not found"));
  EXPECT_THAT(RuntimeErrorOf([] { ReadCalibration(kData / "opencv_cam0.txt"); }),
              HasSubstr("unknown calibration format"));
}

TEST(Calibration, OpenCvK3CanBeDroppedWithWarning) {
  CalibrationReadOptions options;
  options.ignore_higher_distortion = true;
  std::vector<std::string> warnings;
  const Calibration c = ReadCalibration(kData / "opencv_k3.yml", options, &warnings);
  ASSERT_EQ(c.cameras.size(), 1u);
  ExpectCam0(c.cameras[0]);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_THAT(warnings[0], HasSubstr("k3 = 0.0030000000000000001"));
}

TEST(Calibration, OpenCvImageSizeFromOptions) {
  CalibrationReadOptions options;
  options.image_sizes = {{640, 480}};
  const Calibration c = ReadCalibration(kData / "opencv_no_size.yml", options);
  ExpectCam0(c.cameras[0]);
  // The file's own size wins over the option.
  options.image_sizes = {{320, 240}};
  EXPECT_EQ(ReadCalibration(kData / "opencv_cam0.yml", options).cameras[0].width(), 640);
}

TEST(Calibration, JsonBadInputNamesField) {
  const std::string good = ReadText(kData / "calibration_mm.json");
  struct Case {
    const char* name;
    std::string text;
    std::string expected;
  };
  const std::vector<Case> cases = {
      {"truncated", ReadText(kData / "calibration_truncated.json"), "JSON parse error"},
      {"nan string", Replace(good, "[500, 0, 320]", "[500, \"nan\", 320]"),
       "cameras[0].K[0][1]: expected a finite number, got string \"nan\""},
      {"null", Replace(good, "\"C\": [0, 0, 0]", "\"C\": [0, null, 0]"),
       "cameras[0].C[1]: expected a finite number, got null"},
      {"K shape",
       Replace(good, "[[500, 0, 320], [0, 510, 240], [0, 0, 1]]", "[[500, 0, 320], [0, 510, 240]]"),
       "cameras[0].K: expected a 3x3 matrix"},
      {"row length", Replace(good, "[0, 510, 240]", "[0, 510]"),
       "cameras[0].K[1]: expected an array of 3 numbers"},
      {"not a rotation",
       Replace(good, "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "[[1, 0.2, 0], [0, 1, 0], [0, 0, 1]]"),
       "cameras[0]: Camera \"cam0\": R (cam_from_world rotation) is not orthonormal"},
      {"reflection",
       Replace(good, "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "[[-1, 0, 0], [0, 1, 0], [0, 0, 1]]"),
       "determinant"},
      {"missing C", Replace(good, "\"C\": [0, 0, 0]", "\"D\": [0, 0, 0]"), "cameras[0].C: missing"},
      {"units", Replace(good, "\"units\": \"mm\"", "\"units\": \"cm\""),
       "units: expected \"m\" or \"mm\""},
      {"width", Replace(good, "\"width\": 640", "\"width\": 0"),
       "cameras[0].width: expected an integer > 0"},
      {"duplicate name", Replace(good, "\"name\": \"cam1\"", "\"name\": \"cam0\""),
       "cameras[1]: camera name \"cam0\" is used twice"},
      {"format", Replace(good, "mvpose.calibration", "other"),
       "format: expected \"mvpose.calibration\""},
      {"distortion length",
       Replace(good, "[0.01, -0.02, 0.001, -0.0005]", "[0.01, -0.02, 0.001, -0.0005, 0.1]"),
       "cameras[0].distortion: expected an array of 4 numbers"},
  };
  TempDir dir;
  const fs::path path = dir.path() / "calibration.json";
  for (const Case& c : cases) {
    WriteText(path, c.text);
    const std::string msg = RuntimeErrorOf([&] { ReadCalibration(path); });
    EXPECT_THAT(msg, HasSubstr(c.expected)) << c.name;
    EXPECT_THAT(msg, HasSubstr(path.string())) << c.name;
  }
  EXPECT_THROW(ReadCalibration(kData / "calibration_mm.json", 0.001), std::invalid_argument);
}

TEST(Calibration, WritersRejectBadCalibrations) {
  TempDir dir;
  EXPECT_THROW(WriteCalibration(dir.path() / "c.json", Calibration{}), std::invalid_argument);
  Calibration twice;
  twice.cameras = {sq::ReferenceRig()[0], sq::ReferenceRig()[0]};
  EXPECT_THROW(WriteCalibration(dir.path() / "c.json", twice), std::invalid_argument);
  EXPECT_THROW(WriteCalibrationOpenCV(dir.path() / "c.json", twice), std::invalid_argument);
  EXPECT_FALSE(fs::exists(dir.path() / "c.json"));
}

}  // namespace
}  // namespace mvpose
