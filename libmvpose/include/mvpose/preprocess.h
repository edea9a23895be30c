// Pre-processing of one multi-view frame (method/mvpose.md §1, thesis 3.3):
// background subtraction per view, volume carving of the foreground masks
// into a ground-aligned voxel grid, person blobs (connected components,
// size, ground-distance and mass criteria, the leg cut), re-projected
// cleaner masks, per-view ROI and image scale from the foot point, and the
// scaled per-view crops that the exemplar features are computed on.
//
// World frame: the calibration's, ground plane z = 0, z up (docs/cameras.md).
// Masks are 8-bit single channel, 255 = foreground, 0 = background.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "mvpose/sq/camera.h"

namespace mvpose {

// ---------------------------------------------------------------------------
// Background model: one OpenCV BackgroundSubtractorMOG2 (Zivkovic 2004, the
// adaptive GMM the method cites) per view. Shadows are detected and treated
// as background.

// How the model is initialised for sequences whose subject is present from
// the first frame (the usual case: nobody walks out of the scene first).
enum class BackgroundBootstrap {
  // No initialisation: the first Apply() call starts the model. The subject
  // is absorbed as background wherever it stands in the first frames.
  kNone,
  // Learning pass: the MOG2 models are fed `bootstrap_frames` frames spread
  // evenly over the sequence before the first Apply(). A pixel the subject
  // covers in few of those frames keeps its background mode as the dominant
  // one.
  kLearningPass,
  // Median-cleaned learning pass (default): the per-pixel temporal median of
  // `bootstrap_frames` frames spread over the sequence estimates the empty
  // background; the learning pass then feeds those frames with every pixel
  // that differs from the median by more than `bootstrap_outlier_threshold`
  // (summed absolute difference over the channels) replaced by the median,
  // so the models learn the sensor noise and lighting of the real frames but
  // never the subject (unless it covers a pixel in most of the samples).
  kMedianCleaned,
};

struct BackgroundOptions {
  // MOG2 parameters. history = number of frames of the automatic learning
  // rate 1/history; the default of OpenCV (500 frames = 25 s at 20 fps)
  // follows lighting drift too slowly, 200 frames is used instead.
  int history = 200;
  double var_threshold = 16.0;  // squared Mahalanobis distance (OpenCV default)
  double shadow_threshold = 0.5;  // MOG2 tau: a shadow darkens by at most this factor
  // Learning rate of Apply(): < 0 = automatic (1/history), 0 = frozen model.
  double learning_rate = -1.0;
  BackgroundBootstrap bootstrap = BackgroundBootstrap::kMedianCleaned;
  int bootstrap_frames = 25;
  double bootstrap_outlier_threshold = 45.0;  // grey levels, summed over channels
  // Selective update (Preprocessor::Process): pixels covered by the
  // re-projected person blobs (dilated by protect_dilation_px) are not
  // learnt; the model is fed the running background estimate there
  // instead. Plain MOG2 absorbs a subject that stands still within about
  // (1 - background ratio) x history = 0.1 x 200 frames (1 s at 20 fps).
  // Every protect_period-th update is unprotected, so a ghost (a wrongly
  // learnt background revealed later, which carves like a person) still
  // heals, 1/protect_period times as fast. 0 = never protect.
  int protect_period = 10;
  int protect_dilation_px = 3;
  // Median filter applied to each raw mask (0 or 1 = none; odd size >= 3):
  // removes isolated noise pixels before carving.
  int median_filter = 3;
  // Morphological closing of each mask after the median, with an
  // elliptic kernel whose diameter is this fraction of the image height
  // (rounded to an odd number of pixels; 0 = none, the default; 0.026 is
  // 15 px at 580 rows): fills the holes that clothes of the background's
  // colour leave in a mask. The carving keeps a voxel only where every
  // view's mask holds it, so holes in one view cut the person into pieces
  // below the voxel minimum. docs/preprocessing.md has its measured effect,
  // and why it is not yet the default.
  double closing_fraction = 0.0;

  bool IsValid(std::string* why = nullptr) const;
};

// Supplies the images (one per view, BGR or grey, in calibration order) of a
// frame (or of a background plate); used by the bootstrap learning pass.
using FrameImageLoader = std::function<std::vector<cv::Mat>(int frame)>;

class BackgroundModel {
 public:
  // Throws std::invalid_argument if num_views < 1 or the options are invalid.
  BackgroundModel(int num_views, const BackgroundOptions& options = {});
  ~BackgroundModel();
  BackgroundModel(BackgroundModel&&) noexcept;
  BackgroundModel& operator=(BackgroundModel&&) noexcept;

  // Runs the bootstrap of options().bootstrap (nothing for kNone) over the
  // frames first_frame .. first_frame + num_frames - 1, which `load` returns.
  // Resets the models first. Throws std::invalid_argument for a wrong number
  // of images or inconsistent sizes.
  void Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames);

  // Bootstrap from background plates: `count` (>= 1) images per view of
  // the empty scene, plates 0 .. count - 1 returned by `load_plate` (e.g.
  // Dataset::LoadBackgroundFrame). Unlike Bootstrap() it needs no
  // assumption on how the subject moves, so it also holds a subject that
  // stands still for the whole sequence. Resets the models; the background
  // estimate (bootstrap_background()) and the running estimate are the
  // plates' per-pixel median; the MOG2 models are fed the plates cyclically
  // until max(count, options().bootstrap_frames) samples have been learnt
  // (few plates would otherwise leave the automatic learning rate
  // 1/min(2 n, history) high, so that a subject standing still would soon
  // be absorbed). With kMedianCleaned, plate pixels that differ from the
  // median by more than bootstrap_outlier_threshold are replaced by it (a
  // passer-by in one plate is not learnt); with kNone or kLearningPass the
  // plates are learnt as they are. At most max(bootstrap_frames, 1) plates
  // (spread evenly) are used. Throws std::invalid_argument for count < 1,
  // no loader, a wrong number of images or inconsistent sizes.
  void BootstrapFromPlates(const FrameImageLoader& load_plate, int count);

  // Foreground masks of one frame (one image per view) and the model update
  // with options().learning_rate. Shadows (MOG2 value 127) become 0.
  // Views run in parallel.
  std::vector<cv::Mat> Apply(const std::vector<cv::Mat>& images);
  // The masks only, without learning.
  std::vector<cv::Mat> Classify(const std::vector<cv::Mat>& images) const;
  // Learning only, with the pixels set in protect[v] (8UC1, may be empty)
  // replaced by the running background estimate (see protect_period).
  void Update(const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& protect);

  // The background image estimated by the bootstrap (empty if none ran).
  const std::vector<cv::Mat>& bootstrap_background() const { return background_; }
  const BackgroundOptions& options() const { return options_; }
  int num_views() const { return static_cast<int>(models_.size()); }

 private:
  struct Impl;
  BackgroundOptions options_;
  void CheckImages(const std::vector<cv::Mat>& images, const char* what) const;
  cv::Mat Postprocess(const cv::Mat& raw) const;

  std::vector<std::unique_ptr<Impl>> models_;
  std::vector<cv::Mat> background_;
  std::vector<cv::Mat> running_;  // running background estimate per view (CV_32F)
  long updates_ = 0;
};

// ---------------------------------------------------------------------------
// Voxel grid and volume carving (Laurentini 1994).

struct GridOptions {
  // Extent of the ground-aligned cuboid in metres (x, y on the ground, z up
  // from z = 0) and its voxel counts; reference 10 x 10 x 2 m, 200 x 200 x 75.
  Eigen::Vector3d size{10.0, 10.0, 2.0};
  Eigen::Vector3i cells{200, 200, 75};
  // Centre of the cuboid's ground rectangle; by default the cameras'
  // footprint centre (CamerasFootprintCentre()).
  std::optional<Eigen::Vector2d> centre;

  bool IsValid(std::string* why = nullptr) const;
};

// The ground point under the least-squares point closest to all optical
// axes (where the cameras look). If the axes are (nearly) parallel, the
// mean of the camera centres' ground projections. Needs >= 1 camera.
Eigen::Vector2d CamerasFootprintCentre(const std::vector<sq::Camera>& cameras);

class VoxelGrid {
 public:
  VoxelGrid() = default;
  // `origin` = the world position of the cuboid's corner (min x, min y, z).
  VoxelGrid(const Eigen::Vector3d& origin, const Eigen::Vector3d& size, const Eigen::Vector3i& cells);
  // The grid of `options` (centre from `cameras` if not given).
  static VoxelGrid FromOptions(const GridOptions& options, const std::vector<sq::Camera>& cameras);

  const Eigen::Vector3d& origin() const { return origin_; }
  const Eigen::Vector3d& voxel_size() const { return voxel_size_; }
  const Eigen::Vector3i& cells() const { return cells_; }
  int NumVoxels() const { return cells_.x() * cells_.y() * cells_.z(); }
  double VoxelVolume() const { return voxel_size_.prod(); }
  // Linear index: z fastest, then y, then x (a column of voxels is contiguous).
  int Index(int ix, int iy, int iz) const { return (ix * cells_.y() + iy) * cells_.z() + iz; }
  Eigen::Vector3i Cell(int index) const;
  Eigen::Vector3d Centre(int ix, int iy, int iz) const;
  Eigen::Vector3d Centre(int index) const;

 private:
  Eigen::Vector3d origin_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d voxel_size_ = Eigen::Vector3d::Ones();
  Eigen::Vector3i cells_ = Eigen::Vector3i::Zero();
};

struct CarvingOptions {
  GridOptions grid;
  // A voxel is kept if its centre projects to foreground in at least this
  // many views; 0 = all views (the classic rule, default). A view in which
  // the voxel's centre is behind the camera or outside the image counts as
  // background.
  int min_views = 0;

  bool IsValid(std::string* why = nullptr) const;
};

// Carves foreground masks into the grid. The pixel of every voxel centre in
// every view is precomputed once (distortion included), so carving a frame
// is one table look-up per voxel and view, with an early exit; parallel
// over voxel columns.
class VolumeCarver {
 public:
  // Throws std::invalid_argument for fewer than 2 cameras, an invalid
  // camera or invalid options.
  VolumeCarver(std::vector<sq::Camera> cameras, const CarvingOptions& options = {});

  // occupancy[grid().Index(...)] = 1 for a kept voxel, else 0. The masks
  // (one per camera, 8UC1 of the camera's size; nonzero = foreground) are
  // checked: std::invalid_argument names the view and what is wrong.
  void Carve(const std::vector<cv::Mat>& masks, std::vector<std::uint8_t>* occupancy) const;
  std::vector<std::uint8_t> Carve(const std::vector<cv::Mat>& masks) const;

  const VoxelGrid& grid() const { return grid_; }
  const std::vector<sq::Camera>& cameras() const { return cameras_; }
  int required_views() const { return required_views_; }
  // Pixel index (y * width + x) of voxel `voxel`'s centre in view `view`,
  // -1 if it is not seen.
  int PixelIndex(int view, int voxel) const { return pixel_[view][voxel]; }

 private:
  std::vector<sq::Camera> cameras_;
  VoxelGrid grid_;
  int required_views_ = 0;
  std::vector<std::vector<std::int32_t>> pixel_;
};

// ---------------------------------------------------------------------------
// Blobs.

struct BlobOptions {
  // N_VoxelThresh: components with fewer voxels are dropped.
  int min_voxels = 5000;
  // Components whose lowest voxel's bottom face is more than this above the
  // ground are dropped (the method gives no value: a person stands on the
  // ground, a carving artefact floating in the air does not). Just below
  // h_torso: legs are often missing from the masks (dark trousers on a dark
  // floor, shadows taken as background) and only the voxels above h_torso
  // are used; 0.25 m lost every frame of such a subject.
  double max_ground_gap = 0.65;
  // m_min: a component is an object only if, in its mass image (occupied
  // voxels accumulated along z per ground cell), the largest entry reaches
  // min_mass x (number of voxels of a column), i.e. with the defaults if
  // some ground cell carries >= 1 m of occupied voxels. This is our reading
  // of "50 % mass" (not stated in the method): it keeps tall standing
  // objects and rejects flat ones (lit or shadowed floor, benches, bags).
  double min_mass = 0.5;
  // h_torso: voxels whose centre lies below this height are removed before
  // re-projection (the legs).
  double torso_cut_height = 0.7;
  // 26-connectivity (default) or 6-connectivity for the components.
  bool connectivity26 = true;

  bool IsValid(std::string* why = nullptr) const;
};

// A connected component of occupied voxels.
struct VoxelComponent {
  std::vector<int> voxels;  // grid indices
  int min_iz = 0;
  int max_iz = 0;
  int max_column_mass = 0;  // largest entry of the component's mass image
};

struct BlobStats {
  int components = 0;        // connected components found
  int rejected_small = 0;    // fewer than min_voxels
  int rejected_ground = 0;   // too far above the ground
  int rejected_mass = 0;     // mass criterion not met
  int accepted = 0;
  // "17 components: 12 below the voxel minimum, 3 too far above the
  // ground, 2 failing the mass criterion, 0 accepted".
  std::string ToString() const;
};

// Connected components of `occupancy` (VolumeCarver::Carve()) that pass the
// size, ground-distance and mass criteria, largest first.
std::vector<VoxelComponent> FindBlobs(const VoxelGrid& grid, const std::vector<std::uint8_t>& occupancy,
                                      const BlobOptions& options, BlobStats* stats = nullptr);

// Re-projects voxels into a camera: each voxel's cube is projected (its 8
// corners, distortion included) and the convex hull of the corners is
// filled, so adjacent voxels leave no holes (centres alone would). 8UC1 of
// the camera's size, 255 = covered. Voxels with a corner behind the camera
// are skipped.
cv::Mat ReprojectVoxels(const VoxelGrid& grid, const std::vector<int>& voxels, const sq::Camera& camera);

// ---------------------------------------------------------------------------
// Scale and crops.

// The camera's image magnification at world point X in pixels per metre:
// sqrt(|det|) of the projection Jacobian restricted to the plane through X
// perpendicular to the optical axis. For a pinhole camera this is
// sqrt(fx fy) / depth(X); distortion changes it locally.
double PixelsPerMetre(const sq::Camera& camera, const Eigen::Vector3d& X);

// One blob in one view, scaled for the exemplar features: the scaled image
// is defined by pixel_scaled = scale * pixel_original (pixel centres, the
// (0,0)-is-a-pixel-centre convention), and the crop is the part of it
// inside scaled_roi.
struct ViewCrop {
  bool visible = false;   // false if the blob is not seen in this view (empty ROI)
  cv::Rect roi;           // ROI in the original image
  double scale = 1.0;     // scaled = scale * original
  cv::Rect scaled_roi;    // the crop's rectangle in scaled-image coordinates
  cv::Mat grey;           // 8UC1, scaled_roi.size()
  cv::Mat colour;         // 8UC3 BGR, scaled_roi.size() (only if asked for)
  cv::Mat mask;           // 8UC1, scaled_roi.size(), 255 = re-projected blob
};

// The crop of `image` (8UC1 or 8UC3) and `mask` (8UC1, same size) over
// `roi`, mapped by pixel_scaled = scale * pixel_original. scaled_roi =
// [floor(scale x0), ceil(scale x1)) x [floor(scale y0), ceil(scale y1)) for
// roi = [x0, x1) x [y0, y1). The image is low-pass filtered before a
// down-scaling (Gaussian, sigma = 0.5 sqrt(1/scale^2 - 1)) against
// aliasing; the mask is interpolated bilinearly and thresholded at 50 %.
ViewCrop MakeScaledCrop(const cv::Mat& image, const cv::Mat& mask, const cv::Rect& roi, double scale,
                        bool keep_colour);

// ---------------------------------------------------------------------------
// The pre-processing stage.

struct PersonBlob {
  int voxel_count = 0;        // voxels of the whole component
  int upper_voxel_count = 0;  // voxels left after the leg cut
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();        // of the whole component
  Eigen::Vector3d upper_centroid = Eigen::Vector3d::Zero();  // after the leg cut
  // The centroid of the whole component projected onto the ground (z = 0).
  Eigen::Vector3d foot_point = Eigen::Vector3d::Zero();
  double top_height = 0;  // highest voxel's top face (m)
  // Per view (calibration order):
  std::vector<cv::Mat> masks;   // re-projected upper-body mask, full image size
  std::vector<cv::Rect> rois;   // bounding box of the mask plus the margin, clipped; empty if unseen
  std::vector<double> scales;   // image scale for the exemplars
  std::vector<ViewCrop> crops;  // scaled grey image, mask and scaled ROI
  std::vector<int> voxels;      // grid indices of the voxels after the leg cut
  std::vector<int> all_voxels;  // grid indices of the whole component
};

struct PreprocessTimings {
  double background = 0;    // MOG2 apply (all views)
  double carving = 0;       // volume carving
  double blobs = 0;         // components and criteria
  double reprojection = 0;  // leg cut, centroids, re-projected masks
  double crops = 0;         // ROI, scale, scaled crops
  double total = 0;
};

struct FramePreprocessing {
  int frame = 0;
  std::vector<cv::Mat> foreground;  // background-subtraction masks per view
  std::vector<PersonBlob> blobs;    // largest first
  BlobStats blob_stats;
  int occupied_voxels = 0;
  PreprocessTimings seconds;
};

struct PreprocessOptions {
  BackgroundOptions background;
  CarvingOptions carving;
  BlobOptions blobs;
  // Keep at most this many blobs (largest first); the method's scenes have
  // 1 or 2 people. 0 = no limit.
  int max_people = 2;
  // ROI margin around the re-projected mask's bounding box: this fraction
  // of the box's larger side, at least roi_margin_min_px pixels.
  double roi_margin_fraction = 0.1;
  int roi_margin_min_px = 8;
  // Exemplar resolution in pixels per metre (the caller passes the value of
  // its exemplar tree) and the height above the foot point at which the
  // camera's magnification is taken (the torso centre of a standing adult).
  double exemplar_pixels_per_metre = 80.0;
  double scale_point_height = 1.0;
  double min_scale = 0.1;
  double max_scale = 4.0;
  bool keep_colour_crop = false;
  // Keep the occupancy grid of the last frame (for diagnostics).
  bool keep_occupancy = false;

  bool IsValid(std::string* why = nullptr) const;
};

class Preprocessor {
 public:
  // Throws std::invalid_argument for fewer than 2 cameras or invalid options.
  Preprocessor(std::vector<sq::Camera> cameras, const PreprocessOptions& options = {});

  // Background bootstrap from the sequence (BackgroundModel::Bootstrap).
  void Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames);
  // Background bootstrap from plates of the empty scene
  // (BackgroundModel::BootstrapFromPlates); the plates must have the
  // cameras' sizes (std::invalid_argument).
  void BootstrapFromPlates(const FrameImageLoader& load_plate, int num_plates);
  // From the plates if num_plates > 0 (a dataset's NumBackgroundFrames()),
  // else from the sequence: the call for a dataset whether or not it has
  // plates. `load` is not called when plates are used.
  void Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames,
                 const FrameImageLoader& load_plate, int num_plates);

  // One frame: images in calibration order, each of its camera's size (BGR
  // or grey). Frames should be passed in temporal order (the background
  // model learns online). Throws std::invalid_argument for a wrong number of
  // images or a wrong size.
  FramePreprocessing Process(int frame, const std::vector<cv::Mat>& images);

  // The per-blob part of Process() on given foreground masks (no background
  // model involved): carving, blobs, re-projection, ROI, scale and crops.
  FramePreprocessing ProcessMasks(int frame, const std::vector<cv::Mat>& images,
                                  const std::vector<cv::Mat>& masks);

  // The image scale of view `view` for a person standing at `foot_point`:
  // exemplar_pixels_per_metre / PixelsPerMetre(camera, foot_point + height),
  // clamped to [min_scale, max_scale].
  double ImageScale(int view, const Eigen::Vector3d& foot_point) const;

  const PreprocessOptions& options() const { return options_; }
  const VolumeCarver& carver() const { return carver_; }
  const BackgroundModel& background() const { return background_; }
  const std::vector<sq::Camera>& cameras() const { return carver_.cameras(); }
  // The occupancy of the last frame (if options().keep_occupancy).
  const std::vector<std::uint8_t>& last_occupancy() const { return occupancy_; }

 private:
  void CheckImages(const std::vector<cv::Mat>& images, const char* what) const;

  PreprocessOptions options_;
  VolumeCarver carver_;
  BackgroundModel background_;
  std::vector<std::uint8_t> occupancy_;
};

}  // namespace mvpose
