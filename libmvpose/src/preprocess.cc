// The pre-processing stage (method/mvpose.md §1): background subtraction,
// carving, person blobs, re-projected masks, ROI, image scale and the scaled
// crops for the exemplar features.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>

#include "mvpose/preprocess.h"

namespace mvpose {

namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

double PixelsPerMetre(const sq::Camera& camera, const Eigen::Vector3d& X) {
  if (!(camera.Depth(X) > 0))
    throw std::invalid_argument("PixelsPerMetre: the point is not in front of camera " + camera.name());
  // J_pixel_wrt_point along the camera's x and y axes (the plane through X
  // perpendicular to the optical axis).
  const Eigen::Matrix<double, 2, 3> J = camera.ProjectionJacobian(X);
  const Eigen::Matrix2d J_plane = (J * camera.R().transpose()).leftCols<2>();
  return std::sqrt(std::abs(J_plane.determinant()));
}

ViewCrop MakeScaledCrop(const cv::Mat& image, const cv::Mat& mask, const cv::Rect& roi_in, double scale,
                        bool keep_colour) {
  if (image.empty() || image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3))
    throw std::invalid_argument("MakeScaledCrop: image must be 8-bit grey or BGR");
  if (mask.type() != CV_8UC1 || mask.size() != image.size())
    throw std::invalid_argument("MakeScaledCrop: mask must be 8UC1 of the image's size");
  if (!(std::isfinite(scale) && scale > 0))
    throw std::invalid_argument("MakeScaledCrop: scale = " + std::to_string(scale) + ": expected > 0");
  ViewCrop crop;
  crop.scale = scale;
  crop.roi = roi_in & cv::Rect(0, 0, image.cols, image.rows);
  if (crop.roi.empty()) return crop;
  const int x0 = crop.roi.x, y0 = crop.roi.y;
  const int x1 = crop.roi.x + crop.roi.width, y1 = crop.roi.y + crop.roi.height;
  // The scaled image spans pixel centres 0 .. scale * (W - 1).
  const int max_x = static_cast<int>(std::floor(scale * (image.cols - 1))) + 1;
  const int max_y = static_cast<int>(std::floor(scale * (image.rows - 1))) + 1;
  const int sx0 = std::clamp(static_cast<int>(std::floor(scale * x0)), 0, max_x);
  const int sy0 = std::clamp(static_cast<int>(std::floor(scale * y0)), 0, max_y);
  const int sx1 = std::clamp(static_cast<int>(std::ceil(scale * x1)), 0, max_x);
  const int sy1 = std::clamp(static_cast<int>(std::ceil(scale * y1)), 0, max_y);
  crop.scaled_roi = cv::Rect(sx0, sy0, sx1 - sx0, sy1 - sy0);
  if (crop.scaled_roi.empty()) return crop;
  crop.visible = true;

  // Source region: the ROI plus room for the interpolation and the
  // anti-alias filter.
  const double sigma = scale < 1 ? 0.5 * std::sqrt(1.0 / (scale * scale) - 1.0) : 0.0;
  const int pad = 2 + static_cast<int>(std::ceil(3 * sigma));
  const cv::Rect src_rect =
      cv::Rect(x0 - pad, y0 - pad, x1 - x0 + 2 * pad, y1 - y0 + 2 * pad) & cv::Rect(0, 0, image.cols, image.rows);
  cv::Mat src = image(src_rect);
  if (sigma > 0.05) {
    cv::Mat blurred;
    cv::GaussianBlur(src, blurred, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
    src = blurred;
  }
  // scaled = scale * original, crop = scaled - (sx0, sy0), original = src + src_rect.tl().
  const cv::Matx23d M(scale, 0, scale * src_rect.x - sx0, 0, scale, scale * src_rect.y - sy0);
  const cv::Size size = crop.scaled_roi.size();
  cv::Mat grey_src;
  if (src.channels() == 3)
    cv::cvtColor(src, grey_src, cv::COLOR_BGR2GRAY);
  else
    grey_src = src;
  cv::warpAffine(grey_src, crop.grey, M, size, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  if (keep_colour) {
    cv::Mat colour_src = src;
    if (src.channels() == 1) cv::cvtColor(src, colour_src, cv::COLOR_GRAY2BGR);
    cv::warpAffine(colour_src, crop.colour, M, size, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  }
  cv::Mat mask_scaled;
  cv::warpAffine(mask(src_rect), mask_scaled, M, size, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  crop.mask = mask_scaled >= 128;
  return crop;
}

// ---------------------------------------------------------------------------

bool PreprocessOptions::IsValid(std::string* why) const {
  if (!background.IsValid(why) || !carving.IsValid(why) || !blobs.IsValid(why)) return false;
  auto fail = [&](const std::string& m) {
    if (why) *why = "preprocess options: " + m;
    return false;
  };
  if (max_people < 0) return fail("max_people must be >= 0");
  if (!(roi_margin_fraction >= 0)) return fail("roi_margin_fraction must be >= 0");
  if (roi_margin_min_px < 0) return fail("roi_margin_min_px must be >= 0");
  if (!(exemplar_pixels_per_metre > 0 && std::isfinite(exemplar_pixels_per_metre)))
    return fail("exemplar_pixels_per_metre must be > 0");
  if (!std::isfinite(scale_point_height)) return fail("scale_point_height must be finite");
  if (!(min_scale > 0 && max_scale >= min_scale && std::isfinite(max_scale)))
    return fail("expected 0 < min_scale <= max_scale");
  return true;
}

namespace {

int CheckedViews(const std::vector<sq::Camera>& cameras) {
  if (cameras.size() < 2)
    throw std::invalid_argument("Preprocessor: " + std::to_string(cameras.size()) +
                                " cameras, expected at least 2");
  return static_cast<int>(cameras.size());
}

const PreprocessOptions& CheckedOptions(const PreprocessOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("Preprocessor: " + why);
  return options;
}

}  // namespace

Preprocessor::Preprocessor(std::vector<sq::Camera> cameras, const PreprocessOptions& options)
    : options_(CheckedOptions(options)),
      carver_(cameras, options.carving),
      background_(CheckedViews(cameras), options.background) {}

void Preprocessor::Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames) {
  background_.Bootstrap(load, first_frame, num_frames);
}

void Preprocessor::BootstrapFromPlates(const FrameImageLoader& load_plate, int num_plates) {
  if (!load_plate) throw std::invalid_argument("Preprocessor::BootstrapFromPlates: no plate loader");
  background_.BootstrapFromPlates(
      [&](int k) {
        std::vector<cv::Mat> images = load_plate(k);
        CheckImages(images, ("background plate " + std::to_string(k) + ", view").c_str());
        return images;
      },
      num_plates);
}

void Preprocessor::Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames,
                             const FrameImageLoader& load_plate, int num_plates) {
  if (num_plates > 0)
    BootstrapFromPlates(load_plate, num_plates);
  else
    Bootstrap(load, first_frame, num_frames);
}

void Preprocessor::CheckImages(const std::vector<cv::Mat>& images, const char* what) const {
  const auto& cams = cameras();
  if (images.size() != cams.size())
    throw std::invalid_argument(std::string("Preprocessor: ") + what + ": " + std::to_string(images.size()) +
                                " images, expected one per camera (" + std::to_string(cams.size()) + ")");
  for (std::size_t v = 0; v < cams.size(); ++v) {
    const cv::Mat& im = images[v];
    if (im.cols != cams[v].width() || im.rows != cams[v].height())
      throw std::invalid_argument(std::string("Preprocessor: ") + what + " " + std::to_string(v) + " is " +
                                  std::to_string(im.cols) + " x " + std::to_string(im.rows) +
                                  ", camera " + cams[v].name() + " is " + std::to_string(cams[v].width()) +
                                  " x " + std::to_string(cams[v].height()));
    if (im.depth() != CV_8U || (im.channels() != 1 && im.channels() != 3))
      throw std::invalid_argument(std::string("Preprocessor: ") + what + " " + std::to_string(v) +
                                  ": expected an 8-bit grey or BGR image");
  }
}

double Preprocessor::ImageScale(int view, const Eigen::Vector3d& foot_point) const {
  const sq::Camera& cam = cameras().at(view);
  const Eigen::Vector3d X = foot_point + Eigen::Vector3d(0, 0, options_.scale_point_height);
  if (!(cam.Depth(X) > 0)) return options_.max_scale;  // behind the camera: not seen anyway
  const double s = options_.exemplar_pixels_per_metre / PixelsPerMetre(cam, X);
  return std::clamp(s, options_.min_scale, options_.max_scale);
}

FramePreprocessing Preprocessor::Process(int frame, const std::vector<cv::Mat>& images) {
  CheckImages(images, "image");
  const auto t0 = Clock::now();
  std::vector<cv::Mat> masks = background_.Classify(images);
  double t_background = SecondsSince(t0);
  FramePreprocessing out = ProcessMasks(frame, images, masks);
  // Learn the frame, except where the people are (BackgroundOptions::protect_period).
  const auto t1 = Clock::now();
  std::vector<cv::Mat> protect;
  if (options_.background.protect_period > 0 && !out.blobs.empty()) {
    protect.resize(images.size());
    tbb::parallel_for(0, static_cast<int>(images.size()), [&](int v) {
      protect[v] = cv::Mat::zeros(images[v].size(), CV_8UC1);
      for (const PersonBlob& b : out.blobs) protect[v] |= ReprojectVoxels(carver_.grid(), b.all_voxels, cameras()[v]);
    });
  }
  background_.Update(images, protect);
  t_background += SecondsSince(t1);
  out.seconds.background = t_background;
  out.seconds.total += t_background;
  return out;
}

FramePreprocessing Preprocessor::ProcessMasks(int frame, const std::vector<cv::Mat>& images,
                                              const std::vector<cv::Mat>& masks) {
  CheckImages(images, "image");
  CheckImages(masks, "mask");
  const auto& cams = cameras();
  const int num_views = static_cast<int>(cams.size());
  const VoxelGrid& grid = carver_.grid();
  FramePreprocessing out;
  out.frame = frame;
  out.foreground = masks;

  auto t = Clock::now();
  std::vector<std::uint8_t> occupancy;
  carver_.Carve(masks, &occupancy);
  out.occupied_voxels = static_cast<int>(std::count(occupancy.begin(), occupancy.end(), 1));
  out.seconds.carving = SecondsSince(t);

  t = Clock::now();
  std::vector<VoxelComponent> comps = FindBlobs(grid, occupancy, options_.blobs, &out.blob_stats);
  if (options_.max_people > 0 && static_cast<int>(comps.size()) > options_.max_people)
    comps.resize(options_.max_people);
  out.seconds.blobs = SecondsSince(t);
  if (options_.keep_occupancy) occupancy_ = std::move(occupancy);

  t = Clock::now();
  for (const VoxelComponent& comp : comps) {
    PersonBlob blob;
    blob.voxel_count = static_cast<int>(comp.voxels.size());
    blob.all_voxels = comp.voxels;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero(), upper_sum = Eigen::Vector3d::Zero();
    for (int i : comp.voxels) {
      const Eigen::Vector3d X = grid.Centre(i);
      sum += X;
      // method/mvpose.md §1 step 4: the leg cut at h_torso.
      if (X.z() >= options_.blobs.torso_cut_height) {
        upper_sum += X;
        blob.voxels.push_back(i);
      }
    }
    if (blob.voxels.empty()) continue;
    blob.upper_voxel_count = static_cast<int>(blob.voxels.size());
    blob.centroid = sum / blob.voxel_count;
    blob.upper_centroid = upper_sum / blob.upper_voxel_count;
    blob.foot_point = Eigen::Vector3d(blob.centroid.x(), blob.centroid.y(), 0.0);
    blob.top_height = grid.origin().z() + (comp.max_iz + 1) * grid.voxel_size().z();
    blob.masks.resize(num_views);
    tbb::parallel_for(0, num_views, [&](int v) { blob.masks[v] = ReprojectVoxels(grid, blob.voxels, cams[v]); });
    out.blobs.push_back(std::move(blob));
  }
  out.seconds.reprojection = SecondsSince(t);

  t = Clock::now();
  for (PersonBlob& blob : out.blobs) {
    blob.rois.resize(num_views);
    blob.scales.resize(num_views);
    blob.crops.resize(num_views);
    tbb::parallel_for(0, num_views, [&](int v) {
      const cv::Rect box = cv::boundingRect(blob.masks[v]);
      blob.scales[v] = ImageScale(v, blob.foot_point);
      if (box.empty()) {
        blob.crops[v].scale = blob.scales[v];
        return;
      }
      const int margin = std::max(options_.roi_margin_min_px,
                                  static_cast<int>(std::lround(options_.roi_margin_fraction *
                                                               std::max(box.width, box.height))));
      blob.rois[v] = cv::Rect(box.x - margin, box.y - margin, box.width + 2 * margin, box.height + 2 * margin) &
                     cv::Rect(0, 0, cams[v].width(), cams[v].height());
      blob.crops[v] = MakeScaledCrop(images[v], blob.masks[v], blob.rois[v], blob.scales[v],
                                     options_.keep_colour_crop);
    });
  }
  out.seconds.crops = SecondsSince(t);
  out.seconds.total = out.seconds.carving + out.seconds.blobs + out.seconds.reprojection + out.seconds.crops;
  return out;
}

}  // namespace mvpose
