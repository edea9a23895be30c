// The per-frame pose recogniser: pre-processing, hypothesis generation,
// the verification cascade and local optimisation, wired into one object,
// and `mvpose run` over a dataset (writes poses.jsonl).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mvpose/adapt/frame_selection.h"
#include "mvpose/calibration.h"
#include "mvpose/cascade.h"
#include "mvpose/dataset.h"
#include "mvpose/exemplar/features.h"
#include "mvpose/exemplar/likelihood_training.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/preprocess.h"
#include "mvpose/records.h"
#include "mvpose/texture_cue.h"
#include "mvpose/tracker.h"

namespace mvpose {

// Every tunable of the recogniser with the reference defaults
// (method/overview.md and the stage notes). Readable from a JSON object of
// "key": value pairs and overridable by Set("key", "value") (`--set`).
struct PipelineConfig {
  // The reference values, except N_VoxelThresh: 5000 voxels (0.33 m^3) is
  // above the visual hull of one person carved from 3 views here (1500 -
  // 4000 voxels), so the default is 1000 voxels (0.067 m^3, the volume of a
  // 65 kg body: no person's hull is smaller). And the foreground masks are
  // closed with an elliptic kernel of 2.6 % of the image height
  // (preprocess.background.closing_fraction; the method has no closing):
  // without it the carving cut light-shirted subjects into pieces below the
  // voxel minimum, and the person was found in 94 instead of 231 of 240
  // held-out person-frames (docs/preprocessing.md §1). Tree training keeps
  // 0 (TreeTrainingOptions::DefaultConfig).
  static PreprocessOptions DefaultPreprocess() {
    PreprocessOptions p;
    p.blobs.min_voxels = 1000;
    p.background.closing_fraction = 0.026;
    return p;
  }
  // Matching: with the learned thresholds the traversal passes most good
  // and mediocre matches alike (docs/exemplar.md §9), about a million leaf
  // matches per view instead of the method's ~3000. At most 10,000 leaf
  // matches per view go on to pose selection, the best by the matching
  // posterior and then the chamfer score (match.max_leaf_matches; about
  // 370k poses on a 3-view frame of the default tree, the order of the
  // method's K_PosHyp = 300k); 0 is the method (exemplar::MatchOptions'
  // default). match.nms_above_leaves, which also bounds the traversal,
  // stays off: it made tracking follow the turned pose on one of four
  // held-out scenes (docs/exemplar.md §7).
  static GeneratorOptions DefaultGenerator() {
    GeneratorOptions g;
    g.match.max_leaf_matches = 10000;
    return g;
  }
  PreprocessOptions preprocess = DefaultPreprocess();
  exemplar::FeatureOptions features;
  GeneratorOptions generator = DefaultGenerator();
  ExemplarVerifierOptions exemplar_verifier;
  RenderVerifierOptions render_verifier;
  int optimise_top = 50;          // K_PosVerRdrOpt
  int optimise_iterations = 80;   // local optimisation
  double optimise_penalty_weight = 0.5;
  bool optimise = true;
  // The front/back test (an extension, docs/local-optimisation.md §3):
  // each optimised pose's turned twin (tracking::TurnedTwin) is optimised
  // as well (from the twin of its start), and the one with the lower
  // energy E_s + mu E_p is kept.
  // Silhouettes hardly tell a pose from its twin; the contour term on the
  // visible (occlusion-aware) rim and the joint bounds of E_p do.
  bool optimise_twins = false;
  // Temporal integration (`mvpose run --mode track`): K_traj, T, lambda,
  // the delay of the final decision, the detections entering the trellis
  // and the predictions per frame (tracking.md §3-4).
  TrackerOptions tracker;
  // The texture cue of `mvpose run` (texture_cue.h; used when the tree's
  // likelihoods hold texture classes): rho of (A5), the frames learned
  // before it counts, alpha and sigma_0^2 of (A2)/(A3).
  TextureCueOptions texture;
  // Bound of the leaf exemplars' DT cache in MiB (RecognitionModel::leaf_dts,
  // exemplar::LeafDistanceTransforms): -1 = a quarter of the physical
  // memory, 0 = no bound. The results do not depend on it (a dropped DT is
  // rebuilt identically when needed again); a bound below what a frame
  // touches costs the time of rebuilding (docs/performance.md).
  int leaf_dt_cache_mib = -1;
  // The bound in bytes that leaf_dt_cache_mib means on this machine.
  std::int64_t LeafDtCacheBytes() const;

  // The keys Set() and FromJson() accept, each with its current value.
  std::map<std::string, std::string> Values() const;
  // Throws std::invalid_argument naming the key for an unknown key or a
  // value of the wrong type.
  void Set(const std::string& key, const std::string& value);
  std::string ToJson() const;
  static PipelineConfig FromJson(std::string_view text, std::string_view source);
};

// The tree with everything learned for it. The likelihoods live beside the
// tree file: <tree>.likelihoods.json.
struct RecognitionModel {
  sq::BodyShape shape;
  std::shared_ptr<const exemplar::ExemplarTree> tree;
  std::shared_ptr<const exemplar::PoseSpace> pose_space;
  exemplar::TreeBuildOptions build;
  // Shared by copies of the model; its bound is set by the Recogniser
  // from PipelineConfig::leaf_dt_cache_mib.
  std::shared_ptr<exemplar::LeafDistanceTransforms> leaf_dts;
  exemplar::DensitySet likelihoods;
  std::optional<exemplar::MatchLikelihoods> match;
  std::optional<exemplar::SelectionLikelihoods> selection;
  bool has_render_classes = false;
  bool has_texture_classes = false;  // TextureCue::kTargetDensity / kNonTargetDensity present
  exemplar::MonotoneLogRatio render_ratio;
  double render_prior_target = 0.5;

  static std::filesystem::path LikelihoodsPathFor(const std::filesystem::path& tree_file);
  // Opens the tree (refusing one built for another shape unless allowed)
  // and its likelihoods if present.
  static RecognitionModel Load(const std::filesystem::path& tree_file, const sq::BodyShape& shape,
                               bool allow_other_shape = false);
  // From an in-memory tree (tests, the demo).
  static RecognitionModel FromTree(std::shared_ptr<const exemplar::ExemplarTree> tree, const sq::BodyShape& shape);
  void SetLikelihoods(exemplar::DensitySet set);
  std::string Describe() const;
};

struct StageTimings {
  double preprocess = 0, features = 0, matching_selection = 0, exemplar_verification = 0, rendering = 0,
         optimisation = 0, tracking = 0, adaptation = 0, total = 0;
  // The tree traversal inside matching_selection, summed over views (its
  // seconds are part of matching_selection; the rest is pose selection).
  exemplar::MatchStats match;
  exemplar::SelectionStats selection;  // pose selection, summed over people and frames
  EpipolarSearchStats epipolar;        // exemplar-based verification's searches, likewise
  StageTimings& operator+=(const StageTimings& o);
  std::string ToTable(int frames) const;  // like the reference's Table 6.1
};

struct PersonResult {
  int blob_index = 0;              // index into the frame's FramePreprocessing::blobs
  PersonBlob blob;                 // without masks/crops (cleared to save memory)
  std::vector<Hypothesis> ranked;  // final ranking (best first)
};

struct FrameResult {
  int frame = 0;
  std::vector<PersonResult> people;
  StageTimings seconds;
};

// Called after each stage with the stage name and the ranked hypotheses of
// a person, `person` being the blob index (FramePreprocessing::blobs,
// PersonResult::blob_index): evaluation of the best-of-top-K curves.
using StageObserver = std::function<void(const std::string& stage, int person, const std::vector<Hypothesis>&)>;

// Called once per person after the cascade, while the person's PersonFrame
// (views, features) is alive: temporal integration, texture learning and
// other per-person consumers of a frame hook in here. result->blob_index
// and result->blob.foot_point are set; `result->ranked` may be changed
// (e.g. replaced by the tracker's ranking).
using PersonHook = std::function<void(const PersonFrame& frame, PersonResult* result)>;

class Recogniser {
 public:
  Recogniser(const RecognitionModel& model, const Calibration& calibration, PipelineConfig config);
  ~Recogniser();

  void Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames);
  // With empty-scene plates (used when num_plates > 0; docs/datasets.md).
  void Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames, const FrameImageLoader& load_plate,
                 int num_plates);
  // The dataset's plates if it has them, else its frames.
  void Bootstrap(const Dataset& dataset);
  FrameResult Process(int frame, const std::vector<cv::Mat>& images, const StageObserver& observer = {},
                      const PersonHook& hook = {});
  // The same from given foreground masks (no background model).
  FrameResult ProcessWithMasks(int frame, const std::vector<cv::Mat>& images,
                               const std::vector<cv::Mat>& masks, const StageObserver& observer = {},
                               const PersonHook& hook = {});

  // The second half: the cascade on every blob of a pre-processed frame.
  FrameResult RecogniseFrame(int frame, FramePreprocessing pre, const StageObserver& observer = {},
                             const PersonHook& hook = {});
  // Pre-processing only (the first half of Process / ProcessWithMasks).
  FramePreprocessing Preprocess(int frame, const std::vector<cv::Mat>& images);
  FramePreprocessing PreprocessWithMasks(int frame, const std::vector<cv::Mat>& images,
                                         const std::vector<cv::Mat>& masks);

  // The PersonViews of a blob (features at the exemplar scale).
  std::vector<PersonView> MakeViews(const PersonBlob& blob) const;
  // Runs the cascade on prepared views.
  std::vector<Hypothesis> RecognisePerson(const PersonFrame& frame, StageTimings* timings,
                                          const StageObserver& observer, int person) const;
  PersonFrame MakePersonFrame(int frame, std::vector<PersonView> views, const PersonBlob& blob) const;
  // Given poses (e.g. the tracker's predictions) scored by the rendering
  // stage like detections: source_view -1, locations filled, ranked.
  std::vector<Hypothesis> VerifyPoses(const PersonFrame& frame, const std::vector<sq::UpperBodyPose>& poses) const;
  // The local pose optimisation of the cascade (optimise.*) on given poses,
  // in order (in parallel); the poses unchanged when optimise.enabled is
  // false. With optimise.twins, each result is the better of the pose and
  // its turned twin, both optimised.
  std::vector<sq::UpperBodyPose> OptimisePoses(const PersonFrame& frame,
                                               const std::vector<sq::UpperBodyPose>& poses) const;

  // Recognises with `model` from the next frame on (on-line shape
  // adaptation: the same tree adapted to another shape); it must outlive
  // the Recogniser or the next SetModel. The rendering verifier keeps its
  // cues; the pre-processing state (background model) is kept. Throws
  // std::invalid_argument for a tree with another exemplar scale or
  // orientation binning.
  void SetModel(const RecognitionModel& model);
  const RecognitionModel& model() const { return *model_; }

  // Replace a stage (docs/extending.md). Null restores the built-in one.
  void SetGenerator(std::unique_ptr<HypothesisGenerator> generator);
  void SetExemplarVerifier(std::unique_ptr<Verifier> verifier);
  HypothesisGenerator& generator() { return *generator_; }
  Verifier& exemplar_verifier() { return *exemplar_verifier_; }

  const PipelineConfig& config() const { return config_; }
  const Preprocessor& preprocessor() const { return *preprocessor_; }
  RenderVerifier& render_verifier() { return *render_; }

 private:

  const RecognitionModel* model_;
  Calibration calibration_;
  PipelineConfig config_;
  std::unique_ptr<Preprocessor> preprocessor_;
  std::unique_ptr<HypothesisGenerator> generator_;
  std::unique_ptr<Verifier> exemplar_verifier_;
  std::unique_ptr<RenderVerifier> render_;
  struct Optimiser;
  std::unique_ptr<Optimiser> optimiser_;
};

// On-line shape adaptation in RunDataset (method/adapt.md 5.2.7; the
// reference described it and never evaluated it; docs/adaptation.md §7).
// From the `start`-th recovered frame of the run on, every `every`
// recovered frames (with a frame step, only recovered frames count): the
// frames recovered so far (as written: the best trajectory's decisions)
// are searched for the best F by the frame selection; when the selection
// differs from the last one, the shape is fitted to them (starting from
// the model's shape, by the batch fit of `mvpose adapt`), the tree is
// re-rendered for it, and recognition, tracking and texture continue with
// it. The recogniser has one model: it adapts to one person (the id with
// the most records; the tracker's id changes when it loses the person for
// a frame, and those records are merged), and not while more than
// max_crowded_share of the recovered frames hold several people.
struct OnlineAdaptationOptions {
  bool enabled = false;
  int start = 30;
  int every = 10;
  int frames = 8;  // F
  adapt::FrameSelectionMethod selection = adapt::FrameSelectionMethod::kOurs;
  // Frames considered for the selection (evenly spread over those
  // recovered so far; 0 = all).
  int max_candidate_frames = 40;
  double max_crowded_share = 0.2;
  std::uint32_t seed = 1;
  // The front/back test of each fit (AdaptOptions::twins).
  bool twins = false;
  // The last adapted shape is written here at the end (empty = not).
  std::filesystem::path shape_out;

  bool IsValid(std::string* why = nullptr) const;
};

// One on-line adaptation check.
struct OnlineAdaptationStep {
  int frame = 0;                     // after this frame
  std::vector<int> selected_frames;  // empty if skipped
  bool adapted = false;              // a new shape from here on
  std::string note;                  // why not, when not adapted
  std::optional<double> vertex_error_cm;  // of the shape in use afterwards, with the dataset's subject shape
  double seconds = 0;                // selection + fit + tree
};

// One line per check.
std::string OnlineAdaptationTable(const std::vector<OnlineAdaptationStep>& steps);

struct RunOptions {
  std::filesystem::path out;  // poses.jsonl
  PipelineConfig config;
  // kSingle: every frame on its own (the cascade's rank 1). kTrack: the
  // cascade's hypotheses plus verified predictions decoded over time by
  // the List Viterbi (tracker.h), one tracker per person.
  enum class Mode { kSingle, kTrack } mode = Mode::kTrack;
  bool predictions = true;    // kTrack: --no-predictions turns them off
  // kTrack: write the delayed final decision (frame t - delay, replaced in
  // the file as soon as it is known; the last frames from the final
  // back-tracked path) or the immediate rank-1 state.
  bool delayed_output = true;
  // kTrack: also decode the detections alone (a second tracker per person
  // on the same cascade output, without predictions) into this file: the
  // detections-only baseline of the same run at the cost of its List
  // Viterbi updates only. Empty = not written.
  std::filesystem::path detections_only_out;
  // The texture cue (texture_cue.h) in the rendering verifier, learned on
  // line from each frame's rank-1 pose (the best trajectory's when
  // tracking), when the model has learned texture classes; false =
  // shape only (--no-texture).
  // Its options are PipelineConfig::texture.
  bool texture = true;
  int candidates = 0;         // --candidates K
  int first_frame = -1, num_frames = -1;  // -1 = the whole dataset
  int frame_step = 1;                     // recover every frame_step-th frame (all are pre-processed)
  bool use_true_masks = false;  // diagnostics: the dataset's masks instead of background subtraction
  // Diagnostics: per frame <masks_out>/frame_<F>.png, the pre-processing
  // overlay (DrawPreprocessingOverlay); empty = none.
  std::filesystem::path masks_out;
  // With ground truth: the error of the best among the top K after each
  // stage (the reference's Fig. 3.13), for these K.
  std::vector<int> stage_report_k;
  OnlineAdaptationOptions online_adaptation;
};

// Best-of-top-K pose error per stage (Fig. 3.13): mean over person-frames
// of min_{k < K} d_x(hypothesis k, truth), metres. Before a 3D position
// exists (after pose selection) hypotheses are compared root-aligned.
struct StageReport {
  std::vector<int> k;
  std::vector<std::string> stages;                 // in cascade order
  std::map<std::string, std::vector<double>> sum;  // per stage, per K
  std::map<std::string, int> count;
  std::map<std::string, double> mean_hypotheses;   // mean list length
  void Add(const std::string& stage, const std::vector<Hypothesis>& ranked, const sq::BodyShape& shape,
           const sq::UpperBodyPose& truth);
  std::string ToTable() const;  // cm
};

struct RunSummary {
  int frames = 0;
  int people_records = 0;
  bool texture = false;  // the texture cue was used
  StageTimings seconds;
  StageReport stages;  // filled if RunOptions::stage_report_k is set
  // Frames in which pre-processing found no person, and why for the first
  // few of them ("frame 3: no person blob: ..." with BlobStats::ToString).
  int frames_without_person = 0;
  std::vector<std::string> notes;
  std::vector<OnlineAdaptationStep> adaptations;  // RunOptions::online_adaptation
  sq::BodyShape final_shape;                      // the shape in use at the end
  std::string ToString() const;
};

RunSummary RunDataset(const Dataset& dataset, const RecognitionModel& model, const RunOptions& options,
                      const std::function<void(int done, int total)>& progress = {});

// The frames [first, last) a run covers: first_frame (-1 = the dataset's
// first) and num_frames (-1 = to the end, clipped to it). Throws
// std::invalid_argument naming `who` for a first frame outside the dataset.
std::pair<int, int> RunFrameRange(const DatasetInfo& info, int first_frame, int num_frames, const std::string& who);

// Pre-processing of a dataset frame: background subtraction, or the
// dataset's own masks with use_true_masks.
FramePreprocessing PreprocessDatasetFrame(Recogniser& recogniser, const Dataset& dataset, int frame,
                                          const std::vector<cv::Mat>& images, bool use_true_masks);

// The ground-truth person whose torso is nearest to `foot_point` on the
// ground, if within `radius` metres (else null): how a carved blob is
// paired with the truth for training and for the stage report.
const PersonRecord* NearestTruth(const FrameRecord& truth, const Eigen::Vector3d& foot_point, double radius = 0.75);

// One output record for a ranked person (pose, position, locations,
// score; with `candidates` the next K as candidates, each with its pose,
// position, locations and score, and everyone's probability
// exp(score) / sum over the written list).
PersonRecord ToRecord(int id, const sq::BodyShape& shape, const std::vector<Hypothesis>& ranked, int candidates);

// Run modes by name ("single", "track"); std::invalid_argument otherwise.
RunOptions::Mode RunModeFromName(const std::string& name);

}  // namespace mvpose
