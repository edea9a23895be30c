// Shape model adaptation of a dataset (method/adapt.md B1 step 2,
// `mvpose adapt`): from the poses a pose-recovery run wrote (poses.jsonl,
// records.h), the observations of every frame of one person
// (adapt::AdaptationFrame), the frame selection of B3 and the batch
// shape/pose fit of B4-B5 (adapt::AdaptShape).
//
// Observations (the choices made here):
// - Scene edges: per camera, Canny edges (exemplar::ExtractEdges with the
//   pipeline's FeatureOptions) kept where the 3x3-dilated foreground is
//   set, inside a region around the projected posed model, and their
//   Euclidean distance transform (adapt::MakeDistanceMap). Unlike the
//   pipeline's PersonView features (whose foreground is the re-projected
//   blob after the leg cut), the foreground is the whole background
//   subtraction mask, so the legs of the full-body model have edges to fit.
//   The foreground comes from the pipeline's background model
//   (BackgroundModel, bootstrapped from the dataset's background plates if
//   it has any, else from the sequence; Classify, no learning, so frames
//   can be taken in any order), or from the dataset's true masks
//   (use_true_masks, diagnostics).
// - Resolution: the original images (pixels_per_metre = 0, default), or an
//   image scaled to pixels_per_metre at the person (as the pipeline's
//   exemplar scale, Preprocessor::ImageScale); E_s is in the pixels of the
//   image the transform was computed on.
// - Region: the bounding box of the posed model's projection, enlarged by
//   roi_margin of its larger side (at least roi_margin_min_px), clipped to
//   the image. Every frame has one view per camera, in calibration order
//   (the batch fit needs the same views in every frame); a camera that
//   does not see the model gets a map without edges (the truncation
//   everywhere: a constant, no gradient) and no colour.
// - Outline (E_o, optional, an extension): the outer contours of the
//   foreground in the region (cv::findContours), every outline_step-th
//   point, in the DT's index coordinates. Other foreground in the region
//   (passers-by, clutter) adds outline points far from the model, which
//   E_o's truncation turns into a constant.
// - Colour (E_t, optional): the crop over the same grid, Gaussian-smoothed
//   (colour_blur_sigma), normalised by adapt::NormaliseColour (A1) and
//   multiplied by colour_scale = 255, so that the channels sum to ~255 on
//   a uniform patch (the 0..255 scale that lambda = 0.003 was tuned for,
//   method/adapt.md E.7).
// - Legs (method/adapt.md E.4): a pose with all 25 entries (pose_dim 25,
//   e.g. ground truth) is used as it is. An upper-body pose (the
//   recogniser's output) gets standing legs: knees straight and each hip
//   turned so that the leg hangs vertically in the world from the hip
//   joint the torso pose places (StandingPose); the batch fit then adapts
//   them with the rest of the pose.
// - Person: AdaptOptions::person_id, or (-1) the only person of the poses
//   file. The best pose of each frame is the person record's pose (not a
//   candidate).
// - Ground-truth shape: a dataset's subject shapes are stored per subject
//   (shapes/<id>.json); the generator numbers people like its subjects
//   (person id k = subject k of dataset.json), which SubjectShapeOfPerson
//   relies on.
#pragma once

#include <array>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "mvpose/adapt/adaptation_frame.h"
#include "mvpose/adapt/frame_selection.h"
#include "mvpose/dataset.h"
#include "mvpose/exemplar/features.h"
#include "mvpose/preprocess.h"
#include "mvpose/records.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"

#include "mvpose/adapt/shape_adaptation.h"
#include "mvpose/adapt/tree_adaptation.h"
#include "mvpose/pipeline.h"

namespace mvpose {

// `upper` with standing legs (see above): straight knees, psi = 0, and hip
// (phi, theta) such that hip -> ankle points down the world z axis (to
// 1e-6 rad); the upper body is unchanged.
sq::FullBodyPose StandingPose(const sq::BodyShape& shape, const sq::UpperBodyPose& upper);

struct AdaptationFrameOptions {
  // Edge extraction and DT truncation (the pipeline's defaults).
  exemplar::FeatureOptions features;
  // 0 = the original images; else the image scale that gives this many
  // pixels per metre at the torso centre of the frame's pose (clamped to
  // [0.1, 4]).
  double pixels_per_metre = 0;
  double roi_margin = 0.15;
  int roi_margin_min_px = 16;
  bool use_true_masks = false;
  BackgroundOptions background;
  // Colour images for E_t.
  bool colour = true;
  double colour_blur_sigma = 1.0;  // pixels of the DT grid; 0 = none
  int colour_box = 7;              // adapt::NormaliseColour's box (pixels of the DT grid)
  double colour_scale = 255.0;
  // The person's silhouette outline for E_o (adapt::AdaptationView::
  // outline): every outline_step-th point of the outer contours of the
  // foreground in the region (DT grid pixels); 0 = none.
  int outline_step = 2;

  bool IsValid(std::string* why = nullptr) const;
};

// Builds AdaptationFrames of one dataset. The frames' distance maps point
// at the dataset's cameras: the dataset must outlive them. Not thread-safe
// (the background model is shared).
class AdaptationFrameBuilder {
 public:
  // Bootstraps the background model (unless options.use_true_masks).
  // `shape` is the body the regions are projected from. Throws
  // std::invalid_argument for invalid options or shape, std::runtime_error
  // for unreadable images or, with use_true_masks, a dataset without masks.
  AdaptationFrameBuilder(const Dataset& dataset, const sq::BodyShape& shape,
                         const AdaptationFrameOptions& options = {});
  ~AdaptationFrameBuilder();
  AdaptationFrameBuilder(AdaptationFrameBuilder&&) noexcept;
  AdaptationFrameBuilder& operator=(AdaptationFrameBuilder&&) noexcept;

  // The observations of dataset frame `frame` for a person in `pose`
  // (colour images if with_colour and options().colour); *seen_views (if
  // given) = the number of cameras that see the model. Throws
  // std::invalid_argument for a frame outside the dataset or a pose that is
  // not finite.
  adapt::AdaptationFrame Build(int frame, const sq::FullBodyPose& pose, bool with_colour = true,
                               int* seen_views = nullptr) const;

  const AdaptationFrameOptions& options() const { return options_; }

 private:
  const Dataset* dataset_;
  sq::BodyShape shape_;
  // Surface points per part type (primitive frame) for the regions.
  std::array<std::vector<Eigen::Vector3d>, sq::kNumPartTypes> outline_points_;
  AdaptationFrameOptions options_;
  std::unique_ptr<BackgroundModel> background_;
};

// The observations of one dataset kept between AdaptDatasetShape calls:
// the adaptation experiment fits several methods to the same recovered
// poses, and on-line adaptation selects again among mostly the frames it
// saw at the last check. One AdaptationFrameBuilder (its background model
// bootstrapped once) and the frames it built, by dataset frame, colour
// flag and pose; an entry is used only for the exact pose it was built
// from. Not thread-safe.
class AdaptationObservations {
 public:
  // As AdaptationFrameBuilder.
  AdaptationObservations(const Dataset& dataset, const sq::BodyShape& shape,
                         const AdaptationFrameOptions& options = {});

  // AdaptationFrameBuilder::Build, or a copy of what it returned before for
  // the same frame, pose and colour flag (the images are shared, not
  // copied).
  adapt::AdaptationFrame Get(int frame, const sq::FullBodyPose& pose, bool with_colour = true,
                             int* seen_views = nullptr);
  // Forgets every entry that Get has not returned since the last call, so
  // that memory stays that of one call's frames.
  void DropUnused();

  const Dataset& dataset() const { return *dataset_; }
  const sq::BodyShape& shape() const { return shape_; }
  const AdaptationFrameOptions& options() const { return builder_.options(); }
  int size() const { return static_cast<int>(entries_.size()); }
  int hits() const { return hits_; }
  int builds() const { return builds_; }

 private:
  struct Entry {
    sq::FullBodyPose pose;
    adapt::AdaptationFrame frame;
    int seen_views = 0;
    bool used = false;
  };
  const Dataset* dataset_;
  sq::BodyShape shape_;
  AdaptationFrameBuilder builder_;
  std::map<std::pair<int, bool>, Entry> entries_;
  int hits_ = 0, builds_ = 0;
};

// The best pose of `person_id` (-1: the only person) in every record that
// has that person, in frame order. Full-body poses (pose_dim 25) are kept;
// others get StandingPose. Throws std::runtime_error naming `source` for no
// records, several people when person_id is -1, a person that never
// occurs, or a frame outside `dataset`.
struct PersonTrack {
  int person_id = 0;
  std::vector<int> frames;
  std::vector<sq::FullBodyPose> poses;
  std::vector<bool> standing_legs;  // per frame: the legs are StandingPose's
};
PersonTrack ExtractPersonTrack(const Dataset& dataset, const std::vector<FrameRecord>& poses, int person_id,
                               const sq::BodyShape& shape, const std::string& source = "poses");

// One person per frame, with id 0: the person whose id occurs in most
// records (where a frame has several people), in every frame that has
// one. For one subject whose tracker id changed when it was lost for a
// frame.
std::vector<FrameRecord> DominantPersonRecords(const std::vector<FrameRecord>& records);

// The fraction of the records with people that hold more than one person
// (0 without any).
double CrowdedShare(const std::vector<FrameRecord>& records);

// The ground-truth shape of a person (see above), or nullopt.
std::optional<sq::BodyShape> SubjectShapeOfPerson(const Dataset& dataset, int person_id);
// The same for what needs it (the experiments): std::runtime_error naming
// the dataset when the shape is not there.
sq::BodyShape RequireSubjectShape(const Dataset& dataset, int person_id);

struct AdaptOptions {
  sq::BodyShape initial_shape = sq::BodyShape::Generic();
  int person_id = -1;
  // Consider at most this many frames of the track (evenly spread; 0 =
  // all) for the selection: every candidate's distance maps are held in
  // memory during the selection.
  int max_candidate_frames = 0;
  AdaptationFrameOptions frames;
  adapt::FrameSelectionOptions selection;
  adapt::ShapeAdaptationOptions shape;
  // Skip the shape fit (selection only).
  bool select_only = false;
  // Skip the shape fit if the selection picks exactly these dataset frames
  // (on-line adaptation: adapt only when the selected set changes).
  std::vector<int> unchanged_selection;
  // The front/back test (docs/adaptation.md §4): fit the shape twice, to
  // the selected frames' poses and to their turned twins
  // (tracking::TurnedTwin), and keep the fit with the lower objective. A
  // recovery that follows the person turned front to back fits the
  // silhouettes as well as the truth, and a shape adapted to it is wrong.
  bool twins = false;
  std::string poses_source = "poses";  // names the poses in error messages
};

struct AdaptResult {
  int person_id = 0;
  std::vector<int> candidate_frames;        // dataset frames considered
  adapt::FrameSelectionResult selection;    // indices into candidate_frames
  std::vector<int> selected_frames;         // dataset frames selected
  sq::BodyShape initial_shape;
  sq::BodyShape shape;                      // the adapted shape (= initial if not adapted)
  std::vector<sq::FullBodyPose> initial_poses;  // of the selected frames
  std::vector<sq::FullBodyPose> poses;          // adapted (= initial if not adapted)
  bool adapted = false;                     // AdaptShape ran
  double objective_before = 0;
  double objective_after = 0;
  // With options.twins: the fit to the turned twins was the better one
  // (initial_poses are then the twins), and the other fit's objective.
  bool turned = false;
  std::optional<double> other_objective_after;
  int iterations = 0;
  int upper_body_only = 0;                  // selected frames' poses that got standing legs
  std::optional<double> vertex_error_before_cm;  // (Q11) to the subject's true shape, if known
  std::optional<double> vertex_error_after_cm;
  double frames_seconds = 0;                // observations
  double selection_seconds = 0;
  double adaptation_seconds = 0;
};

// Progress: a stage label and counts (called from the calling thread).
using AdaptProgress = std::function<void(const std::string& stage, int done, int total)>;

// Builds the observations of the person's frames, selects
// options.selection.num_frames of them (without colour), rebuilds the
// selected ones (with colour) and runs adapt::AdaptShape on them. Throws
// std::invalid_argument for invalid options and std::runtime_error for bad
// poses (see ExtractPersonTrack) or images.
AdaptResult AdaptDatasetShape(const Dataset& dataset, const std::vector<FrameRecord>& poses,
                              const AdaptOptions& options, const AdaptProgress& progress = {});
// The same with the observations of `observations` (its dataset and frame
// options; options.frames is not used), which keeps the frames this call
// used (AdaptationObservations::DropUnused). Throws std::invalid_argument
// when observations.shape() is not options.initial_shape.
AdaptResult AdaptDatasetShape(AdaptationObservations& observations, const std::vector<FrameRecord>& poses,
                              const AdaptOptions& options, const AdaptProgress& progress = {});

// Pictures of an adaptation: OUT/frame_<F>.png for every selected frame F
// of `result` (of `dataset`), every view cut to the person and scaled to
// `view_height` rows, with the outline and skeleton of the model before
// the fit (result.initial_shape in result.initial_poses), after it
// (result.shape in result.poses) and the dataset's ground truth of that
// frame when it has one (subjects drawn with their shapes). Returns the
// files written (each written to a temporary name, then renamed). Throws
// std::runtime_error for unreadable images or an unwritable folder.
std::vector<std::filesystem::path> WriteAdaptationOverlays(const Dataset& dataset, const AdaptResult& result,
                                                           const std::filesystem::path& out_dir,
                                                           int view_height = 360);

// The body dimensions of (S9) (adapt::AnthropometricDimensions) of several
// shapes as a Markdown table in cm, one column per (label, shape): limb
// lengths, head and torso extents.
std::string BodyDimensionsTable(const std::vector<std::pair<std::string, sq::BodyShape>>& shapes);

// The recognition model of `shape` from `model`, whose tree was built for
// another shape (step 3 of the three-step procedure, and the on-line
// adaptation of `mvpose run`): the tree adapted by adapt::AdaptTree
// (options.method: re-rendered or warped; `report` gets its report), the
// likelihoods of `model` kept (they were learned with its shape). Throws
// what AdaptTree throws.
RecognitionModel AdaptRecognitionModel(const RecognitionModel& model, const sq::BodyShape& shape,
                                       const adapt::TreeAdaptationOptions& options,
                                       adapt::TreeAdaptationReport* report = nullptr,
                                       const adapt::TreeAdaptationProgress& progress = {});

}  // namespace mvpose
