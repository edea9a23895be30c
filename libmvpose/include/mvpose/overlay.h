// Overlays of poses on a dataset's images (`mvpose render`): per person the
// outline of the body model (ray cast silhouette boundary), the skeleton
// and dots at the 8 locations B of the pose error (method/superquadric.md
// (Q10)), coloured by source (ground truth or estimate), every view of a
// frame side by side; and the pose error over time as a plot.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "mvpose/dataset.h"
#include "mvpose/preprocess.h"
#include "mvpose/records.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/raycaster.h"

namespace mvpose {

// Pairs of joints joined by the skeleton lines of the overlays (legs last:
// the pairs from kLeftHip on exist only for full-body poses).
const std::vector<std::pair<sq::Joint, sq::Joint>>& SkeletonEdges();

// kBeforeAdaptation / kAdapted: a shape adaptation's model before and after
// the fit (WriteAdaptationOverlays in adaptation.h).
enum class OverlaySource { kGroundTruth, kEstimate, kBeforeAdaptation, kAdapted };

// The file name of a frame's overlay: "frame_000042.png".
std::string FrameFileName(int frame);

// BGR colour and legend name of a source ("ground truth", "estimate",
// "before adaptation", "adapted").
cv::Scalar OverlayColour(OverlaySource source);
std::string OverlayLabel(OverlaySource source);

// Draws one person into `image` (BGR, the camera's size): the model
// outline of `person.full_pose` ray cast with `raycaster`'s shape (skipped
// if person.pose_dim == 0, i.e. the record has no pose), the skeleton of
// that pose, and dots at the record's 8 locations, with the person's id.
// Points behind the camera are not drawn. Throws std::invalid_argument if
// the image is not 8-bit BGR of the camera's size.
void DrawPersonOverlay(cv::Mat* image, const sq::Camera& camera, const sq::Raycaster& raycaster,
                       const PersonRecord& person, OverlaySource source);

// Title bar and legend (the sources present) at the top of `image`.
void DrawOverlayLegend(cv::Mat* image, const std::string& title,
                       const std::vector<OverlaySource>& sources);

// The models used to draw the people of a dataset.
struct OverlayModels {
  // Ground truth: person id k is drawn with subject k's shape if the
  // dataset has it, else with the generic shape.
  std::vector<std::shared_ptr<const sq::Raycaster>> ground_truth;  // by person id
  std::shared_ptr<const sq::Raycaster> estimate;                    // every estimate
  std::shared_ptr<const sq::Raycaster> fallback;                    // the generic shape

  const sq::Raycaster& ForGroundTruth(int person_id) const;

  // Builds them for `dataset`; `estimate_shape` (nullopt = generic) is the
  // shape of the estimates.
  static OverlayModels ForDataset(const Dataset& dataset,
                                  const std::optional<sq::BodyShape>& estimate_shape = {},
                                  double mesh_spacing = 0.01);
};

// Every view of `frame` side by side (the dataset's images, scaled by
// `scale`), with the ground truth and/or the estimate drawn on them, a title
// bar naming the frame and (if both are given) its pose error.
cv::Mat RenderFrameOverlay(const Dataset& dataset, int frame, const FrameRecord* ground_truth,
                           const FrameRecord* estimate, const OverlayModels& models,
                           double scale = 1.0, const std::string& note = {});

// People drawn in one colour, each with its model (models[i] draws
// people[i]; the models must outlive the call).
struct OverlayLayer {
  OverlaySource source = OverlaySource::kEstimate;
  std::vector<PersonRecord> people;
  std::vector<const sq::Raycaster*> models;
  bool marks = true;  // dots at the 8 locations and the id label
};

// Every view of `frame` side by side (scaled by `scale`) with the layers
// drawn in order, a title bar naming the frame (and `note`) and a legend of
// the layers' sources. crop_height > 0: each view is cut to the people
// drawn (a margin of 40 % around their joints) and scaled to crop_height
// rows. Throws std::invalid_argument for a scale outside 0.1 .. 4, a crop
// height outside 0 .. 4000 or a layer whose models do not match its people.
cv::Mat RenderOverlayLayers(const Dataset& dataset, int frame, const std::vector<OverlayLayer>& layers,
                            double scale = 1.0, const std::string& note = {}, int crop_height = 0);

struct RenderOptions {
  std::filesystem::path out_dir;
  // Frames to render, inclusive; nullopt = the dataset's first / last.
  std::optional<int> first_frame, last_frame;
  int frame_step = 1;     // every n-th frame of the range
  // Of the frames rendered, every n-th (counted from the first) is written
  // as a PNG; the video gets them all.
  int png_step = 1;
  double scale = 1.0;     // image scale of the overlays (0.1 .. 4)
  bool video = false;     // also OUT/overlay.mp4
  bool ground_truth = true;  // draw the dataset's ground truth if it has one
  std::optional<sq::BodyShape> estimate_shape;  // nullopt = generic
  double mesh_spacing = 0.01;  // of the model meshes (metres)
  double correct_threshold_m = 0.10;  // the "correct" line of error.png

  bool IsValid(std::string* why = nullptr) const;
};

struct RenderSummary {
  int frames_rendered = 0;
  int pngs_written = 0;
  bool video_written = false;
  bool error_plot_written = false;
  double mean_error_cm = 0;  // of the evaluated frames; NaN if no evaluation
  std::vector<std::filesystem::path> written_files;
  // Things the caller should know: estimates of frames absent from the
  // dataset, a video writer that could not open, ...
  std::vector<std::string> notes;

  std::string ToString() const;
};

// Pre-processing at a glance: the views side by side (scaled by `scale`),
// the background-subtraction foreground tinted red, each person blob's
// re-projected mask outlined in green with its ROI, and a caption with the
// frame, the blob statistics and the occupied voxels.
cv::Mat DrawPreprocessingOverlay(const std::vector<cv::Mat>& images, const FramePreprocessing& pre,
                                 double scale = 0.5);

// Writes OUT/frame_<F>.png (F zero-padded to 6 digits) for each selected
// frame (thinned by png_step), OUT/overlay.mp4 if options.video (if the writer cannot open, a
// note, not an error), and OUT/error.png (pose error per frame in cm, with
// the "correct" threshold) when estimates and ground truth both exist.
// `estimates` may be empty. Estimate frames not in the dataset are skipped
// and noted. progress(done, total) runs on the calling thread. Throws
// std::invalid_argument for invalid options or a range outside the
// dataset, std::runtime_error for unreadable images or unwritable output.
RenderSummary RenderOverlays(const Dataset& dataset, const std::vector<FrameRecord>& estimates,
                             const RenderOptions& options,
                             const std::function<void(int done, int total)>& progress = {});

}  // namespace mvpose
