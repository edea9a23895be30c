#include "mvpose/pipeline.h"

#include <algorithm>
#include <functional>
#include <chrono>
#include <tuple>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <variant>
#include <limits>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "mvpose/adapt/contour_objective.h"
#include "mvpose/adapt/local_optimizer.h"
#include "mvpose/adaptation.h"
#include "mvpose/atomic_file.h"
#include "mvpose/overlay.h"
#include "mvpose/plot.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/tracking/inverse_kinematics.h"

namespace mvpose {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// A key whose value is one of a few names (an enum in the options).
struct ChoicePtr {
  std::function<std::string()> get;
  std::function<void(const std::string&)> set;  // the value is one of `names`
  std::vector<std::string> names;
};

// A ChoicePtr for an enum field from one table of (name, value) pairs.
template <class E>
ChoicePtr Choice(E* field, std::vector<std::pair<std::string, E>> table) {
  ChoicePtr c;
  for (const auto& entry : table) c.names.push_back(entry.first);
  c.get = [field, table] {
    for (const auto& [name, value] : table)
      if (*field == value) return name;
    return std::string("?");
  };
  c.set = [field, table](const std::string& text) {
    for (const auto& [name, value] : table)
      if (name == text) *field = value;
  };
  return c;
}

using FieldPtr = std::variant<int*, double*, float*, bool*, ChoicePtr>;
struct Field {
  const char* key;
  FieldPtr ptr;
};

// The configuration keys (one table, so JSON, --set and Values() agree).
std::vector<Field> Fields(PipelineConfig& c) {
  auto& p = c.preprocess;
  auto& g = c.generator;
  auto& e = c.exemplar_verifier;
  return {
      {"preprocess.background.history", &p.background.history},
      {"preprocess.background.var_threshold", &p.background.var_threshold},
      {"preprocess.background.learning_rate", &p.background.learning_rate},
      {"preprocess.background.bootstrap_frames", &p.background.bootstrap_frames},
      {"preprocess.background.median_filter", &p.background.median_filter},
      {"preprocess.background.closing_fraction", &p.background.closing_fraction},
      {"preprocess.carving.min_views", &p.carving.min_views},
      {"preprocess.blobs.min_voxels", &p.blobs.min_voxels},
      {"preprocess.blobs.min_mass", &p.blobs.min_mass},
      {"preprocess.blobs.max_ground_gap", &p.blobs.max_ground_gap},
      {"preprocess.blobs.torso_cut_height", &p.blobs.torso_cut_height},
      {"preprocess.max_people", &p.max_people},
      {"preprocess.roi_margin_fraction", &p.roi_margin_fraction},
      {"features.canny_low", &c.features.canny_low},
      {"features.canny_high", &c.features.canny_high},
      {"features.blur_sigma", &c.features.blur_sigma},
      {"features.orientation_tolerance_bins", &c.features.orientation_tolerance_bins},
      {"features.dt_truncation", &c.features.dt_truncation},
      {"match.nms_pixels", &g.match.nms_pixels},
      {"match.max_leaf_matches", &g.match.max_leaf_matches},
      {"match.nms_above_leaves", &g.match.nms_above_leaves},
      {"select.crop_pixels", &g.selection.crop_pixels},
      {"select.nms_distance", &g.selection.nms_distance},
      {"select.max_candidates", &g.selection.max_candidates},
      {"verify_exemplar.nms_distance", &e.nms_distance},
      {"verify_exemplar.max_keep", &e.max_keep},
      {"verify_exemplar.consistency_distance", &e.consistency_distance},
      {"verify_exemplar.min_torso_height", &e.min_torso_height},
      {"verify_exemplar.max_torso_height", &e.max_torso_height},
      {"verify_exemplar.blob_radius", &e.blob_radius},
      {"verify_render.max_keep", &c.render_verifier.max_keep},
      {"verify_render.monotone_likelihood", &c.render_verifier.monotone_likelihood},
      {"verify_render.exemplar_evidence", &c.render_verifier.exemplar_evidence},
      {"optimise.enabled", &c.optimise},
      {"optimise.top", &c.optimise_top},
      {"optimise.iterations", &c.optimise_iterations},
      {"optimise.penalty_weight", &c.optimise_penalty_weight},
      {"optimise.twins", &c.optimise_twins},
      {"tracker.trajectories", &c.tracker.trajectories},
      {"tracker.window", &c.tracker.window},
      {"tracker.lambda", &c.tracker.lambda},
      {"tracker.delay", &c.tracker.delay},
      {"tracker.states_per_frame", &c.tracker.states_per_frame},
      {"tracker.predictions", &c.tracker.predictions},
      {"tracker.heading_weight", &c.tracker.heading_weight},
      {"tracker.facing_weight", &c.tracker.facing_weight},
      {"tracker.facing_frames", &c.tracker.facing_frames},
      {"tracker.facing_min_speed", &c.tracker.facing_min_speed},
      {"texture.rho", &c.texture.rho},
      {"texture.delay", &c.texture.delay},
      {"texture.alpha", &c.texture.model.alpha},
      {"texture.initial_variance", &c.texture.model.initial_variance},
      {"texture.orientation_speed", &c.texture.orientation_speed},
      {"texture.orientation_frames", &c.texture.orientation_frames},
      {"texture.orientation_max_angle_deg", &c.texture.orientation_max_angle_deg},
      {"memory.leaf_dt_cache_mib", &c.leaf_dt_cache_mib},
      {"tracker.emission", Choice(&c.tracker.emission, {{"likelihood", TrackerOptions::Emission::kLikelihood},
                                                        {"probability", TrackerOptions::Emission::kProbability}})},
  };
}

std::string ValueText(const FieldPtr& p) {
  std::ostringstream s;
  s.precision(10);
  std::visit([&](const auto& v) {
    using T = std::decay_t<decltype(v)>;
    if constexpr (std::is_same_v<T, ChoicePtr>) s << v.get();
    else if constexpr (std::is_same_v<T, bool*>) s << (*v ? "true" : "false");
    else s << *v;
  }, p);
  return s.str();
}

void SetValue(const Field& f, const std::string& text) {
  const std::string where = std::string("configuration key \"") + f.key + "\"";
  std::visit([&](const auto& v) {
    using T = std::remove_pointer_t<std::decay_t<decltype(v)>>;
    if constexpr (std::is_same_v<T, ChoicePtr>) {
      if (std::find(v.names.begin(), v.names.end(), text) == v.names.end()) {
        std::string list;
        for (const std::string& n : v.names) list += (list.empty() ? "" : ", ") + n;
        throw std::invalid_argument(where + ": expected one of " + list + ", got \"" + text + "\"");
      }
      v.set(text);
    } else if constexpr (std::is_same_v<T, bool>) {
      if (text == "true" || text == "1") *v = true;
      else if (text == "false" || text == "0") *v = false;
      else throw std::invalid_argument(where + ": expected true or false, got \"" + text + "\"");
    } else {
      std::istringstream s(text);
      T value{};
      if (!(s >> value) || !(s >> std::ws).eof() || !std::isfinite(static_cast<double>(value)))
        throw std::invalid_argument(where + ": expected a number, got \"" + text + "\"");
      if constexpr (std::is_same_v<T, int>) {
        if (text.find_first_of(".eE") != std::string::npos)
          throw std::invalid_argument(where + ": expected an integer, got \"" + text + "\"");
      }
      *v = value;
    }
  }, f.ptr);
}

std::vector<adapt::DistanceMap> DistanceMaps(const PersonFrame& frame) {
  std::vector<adapt::DistanceMap> maps;
  for (const PersonView& v : frame.views) {
    adapt::DistanceMap m;
    m.camera = v.camera;
    m.dt = v.features.dt.Combined();
    m.offset = v.features.edges.roi.tl();
    m.scale = v.scale;
    m.truncation = v.features.dt.truncation();
    maps.push_back(m);
  }
  return maps;
}

}  // namespace

std::map<std::string, std::string> PipelineConfig::Values() const {
  PipelineConfig copy = *this;
  std::map<std::string, std::string> out;
  for (const Field& f : Fields(copy)) out[f.key] = ValueText(f.ptr);
  return out;
}

std::int64_t PipelineConfig::LeafDtCacheBytes() const {
  if (leaf_dt_cache_mib < -1)
    throw std::invalid_argument("configuration key \"memory.leaf_dt_cache_mib\": expected -1 (a quarter of the "
                                "physical memory), 0 (no bound) or a size in MiB, got " +
                                std::to_string(leaf_dt_cache_mib));
  if (leaf_dt_cache_mib == -1) return exemplar::LeafDistanceTransforms::DefaultMaxBytes();
  return std::int64_t{leaf_dt_cache_mib} * 1024 * 1024;
}

void PipelineConfig::Set(const std::string& key, const std::string& value) {
  for (const Field& f : Fields(*this)) {
    if (key == f.key) {
      SetValue(f, value);
      return;
    }
  }
  throw std::invalid_argument("unknown configuration key \"" + key + "\" (`mvpose run --print-config` lists them)");
}

std::string PipelineConfig::ToJson() const {
  nlohmann::json j = nlohmann::json::object();
  PipelineConfig copy = *this;
  for (const Field& f : Fields(copy)) {
    std::visit([&](const auto& v) {
      if constexpr (std::is_same_v<std::decay_t<decltype(v)>, ChoicePtr>) j[f.key] = v.get();
      else j[f.key] = *v;
    }, f.ptr);
  }
  return j.dump(2);
}

PipelineConfig PipelineConfig::FromJson(std::string_view text, std::string_view source) {
  PipelineConfig c;
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(std::string(source) + ": not valid JSON: " + e.what());
  }
  if (!j.is_object()) throw std::runtime_error(std::string(source) + ": expected a JSON object of \"key\": value");
  for (auto it = j.begin(); it != j.end(); ++it) {
    std::string value;
    if (it->is_boolean()) value = it->get<bool>() ? "true" : "false";
    else if (it->is_number()) value = it->dump();
    else if (it->is_string()) value = it->get<std::string>();
    else
      throw std::runtime_error(std::string(source) + ": \"" + it.key() + "\" must be a number, a boolean or a name");
    try {
      c.Set(it.key(), value);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(std::string(source) + ": " + e.what());
    }
  }
  return c;
}

// ---------------------------------------------------------------------------

std::filesystem::path RecognitionModel::LikelihoodsPathFor(const std::filesystem::path& tree_file) {
  return std::filesystem::path(tree_file.string() + ".likelihoods.json");
}

RecognitionModel RecognitionModel::FromTree(std::shared_ptr<const exemplar::ExemplarTree> tree,
                                            const sq::BodyShape& shape) {
  RecognitionModel m;
  m.shape = shape;
  m.tree = std::move(tree);
  m.build = exemplar::BuildOptionsOf(*m.tree);
  m.pose_space = std::make_shared<exemplar::PoseSpace>(m.build.pose_space, shape);
  m.leaf_dts = std::make_shared<exemplar::LeafDistanceTransforms>(
      *m.tree, m.build.view.orientation_bins, m.build.orientation_tolerance_bins, m.build.dt_truncation,
      m.build.dt_margin, exemplar::LeafDistanceTransforms::DefaultMaxBytes());
  return m;
}

RecognitionModel RecognitionModel::Load(const std::filesystem::path& tree_file, const sq::BodyShape& shape,
                                        bool allow_other_shape) {
  exemplar::ExemplarTree::OpenOptions open;
  open.expected_shape_hash = exemplar::ShapeHash(shape);
  open.allow_other_shape = allow_other_shape;
  auto tree = std::make_shared<exemplar::ExemplarTree>(exemplar::ExemplarTree::Open(tree_file, open));
  RecognitionModel m = FromTree(std::move(tree), shape);
  const auto lik = LikelihoodsPathFor(tree_file);
  if (std::filesystem::exists(lik)) m.SetLikelihoods(exemplar::DensitySet::Read(lik));
  return m;
}

void RecognitionModel::SetLikelihoods(exemplar::DensitySet set) {
  likelihoods = std::move(set);
  match.reset();
  selection.reset();
  if (exemplar::MatchLikelihoods::PresentIn(likelihoods))
    match = exemplar::MatchLikelihoods::FromDensitySet(likelihoods);
  if (exemplar::SelectionLikelihoods::PresentIn(likelihoods))
    selection = exemplar::SelectionLikelihoods::FromDensitySet(likelihoods, static_cast<int>(tree->level(1).size()));
  has_render_classes = likelihoods.Find(RenderVerifier::kTargetDensity) &&
                       likelihoods.Find(RenderVerifier::kNonTargetDensity);
  has_texture_classes = likelihoods.Find(TextureCue::kTargetDensity) && likelihoods.Find(TextureCue::kNonTargetDensity);
  render_ratio = exemplar::MonotoneLogRatio();
  render_prior_target = 0.5;
  if (has_render_classes) {
    render_ratio = exemplar::MonotoneLogRatio(likelihoods.Get(RenderVerifier::kTargetDensity),
                                              likelihoods.Get(RenderVerifier::kNonTargetDensity));
    const auto it = likelihoods.provenance().find(RenderVerifier::kPriorKey);
    if (it != likelihoods.provenance().end()) {
      const double p = std::atof(it->second.c_str());
      if (p > 0 && p < 1) render_prior_target = p;
    }
  }
}

std::string RecognitionModel::Describe() const {
  std::ostringstream s;
  s << "tree: preset " << build.preset << ", " << tree->num_poses() << " poses, levels";
  for (int l = 1; l <= tree->num_levels(); ++l) s << " " << tree->level(l).size();
  s << "; exemplar scale " << build.view.pixels_per_metre << " px/m; likelihoods: matching "
    << (match ? "learned" : "fallback") << ", selection " << (selection ? "learned" : "fallback")
    << ", rendering " << (has_render_classes ? "learned" : "fallback") << ", texture "
    << (has_texture_classes ? "learned" : "none");
  return s.str();
}

StageTimings& StageTimings::operator+=(const StageTimings& o) {
  preprocess += o.preprocess;
  features += o.features;
  matching_selection += o.matching_selection;
  exemplar_verification += o.exemplar_verification;
  rendering += o.rendering;
  optimisation += o.optimisation;
  tracking += o.tracking;
  adaptation += o.adaptation;
  total += o.total;
  match += o.match;
  selection += o.selection;
  epipolar += o.epipolar;
  return *this;
}

std::string StageTimings::ToTable(int frames) const {
  std::ostringstream s;
  const double n = std::max(1, frames);
  auto row = [&](const char* name, double v) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "  %-38s %8.3f s/frame  %5.1f %%\n", name, v / n,
                  total > 0 ? 100.0 * v / total : 0.0);
    s << buf;
  };
  s << "stage timings (" << frames << " frames):\n";
  row("pre-processing (3.3)", preprocess);
  row("edge features and DTs", features);
  row("exemplar matching + pose selection (3.4)", matching_selection);
  if (match.root_locations > 0) {
    row("  of which tree traversal", match.seconds);
    char buf[200];
    s << "    (nodes evaluated/passed per level, per frame:";
    for (int l = 0; l < exemplar::kTreeLevels; ++l) {
      std::snprintf(buf, sizeof buf, " %.0f/%.0f", match.evaluated[l] / n, match.passed[l] / n);
      s << buf;
    }
    if (match.parents_after_nms > 0) {
      std::snprintf(buf, sizeof buf, "; level %d after NMS %.0f", exemplar::kTreeLevels - 1,
                    match.parents_after_nms / n);
      s << buf;
    }
    std::snprintf(buf, sizeof buf, "; leaf matches %.0f, %.0f after NMS)\n", match.leaf_matches_before_nms / n,
                  match.leaf_matches / n);
    s << buf;
    std::snprintf(buf, sizeof buf,
                  "    (pose selection per frame: %.0f of %.0f leaf matches scored by (E3), %.0f of %.0f poses placed)\n",
                  selection.scored / n, selection.leaf_matches / n, selection.embedded / n, selection.poses / n);
    s << buf;
  }
  row("exemplar-based verification (3.5.1)", exemplar_verification);
  if (epipolar.searches > 0) {
    char buf[160];
    std::snprintf(buf, sizeof buf,
                  "    (epipolar searches per frame: %.0f, of them distinct %.0f; %.0f pixels walked, %.0f scored "
                  "by (E3))\n",
                  epipolar.searches / n, epipolar.distinct / n, epipolar.pixels / n, epipolar.scored / n);
    s << buf;
  }
  row("rendering-based verification (3.5.2)", rendering);
  row("local optimisation (3.5.3)", optimisation);
  if (tracking > 0) row("tracking: predictions + List Viterbi (4)", tracking);
  if (adaptation > 0) row("on-line model adaptation (5.2)", adaptation);
  row("total", total);
  return s.str();
}

// ---------------------------------------------------------------------------

struct Recogniser::Optimiser {
  std::unique_ptr<adapt::LocalOptimizer> optimizer;
  // The optimiser of `shape` (none when local optimisation is off).
  void Reset(const PipelineConfig& config, const sq::BodyShape& shape) {
    optimizer.reset();
    if (!config.optimise) return;
    adapt::LocalOptimizerOptions lo;
    lo.penalty_weight = config.optimise_penalty_weight;
    lo.smd.max_iterations = config.optimise_iterations;
    optimizer = std::make_unique<adapt::LocalOptimizer>(shape, lo);
  }
};

Recogniser::Recogniser(const RecognitionModel& model, const Calibration& calibration, PipelineConfig config)
    : model_(&model), calibration_(calibration), config_(std::move(config)) {
  config_.preprocess.exemplar_pixels_per_metre = model_->build.view.pixels_per_metre;
  config_.features.orientation_bins = model_->build.view.orientation_bins;
  if (model_->leaf_dts) model_->leaf_dts->set_max_bytes(config_.LeafDtCacheBytes());
  preprocessor_ = std::make_unique<Preprocessor>(calibration_.cameras, config_.preprocess);
  generator_ = std::make_unique<ExemplarHypothesisGenerator>(config_.generator);
  exemplar_verifier_ = std::make_unique<ExemplarVerifier>(config_.exemplar_verifier);
  render_ = std::make_unique<RenderVerifier>(config_.render_verifier, model_->shape);
  optimiser_ = std::make_unique<Optimiser>();
  optimiser_->Reset(config_, model_->shape);
}

Recogniser::~Recogniser() = default;

void Recogniser::SetModel(const RecognitionModel& model) {
  if (model.build.view.pixels_per_metre != model_->build.view.pixels_per_metre ||
      model.build.view.orientation_bins != model_->build.view.orientation_bins)
    throw std::invalid_argument(
        "Recogniser::SetModel: the new tree has another exemplar scale or orientation binning than the current "
        "one (the pre-processing is set up for the current tree)");
  model_ = &model;
  if (model_->leaf_dts) model_->leaf_dts->set_max_bytes(config_.LeafDtCacheBytes());
  render_->SetShape(model.shape);
  optimiser_->Reset(config_, model.shape);
}

void Recogniser::Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames) {
  preprocessor_->Bootstrap(load, first_frame, num_frames);
}

void Recogniser::Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames,
                           const FrameImageLoader& load_plate, int num_plates) {
  preprocessor_->Bootstrap(load, first_frame, num_frames, load_plate, num_plates);
}

void Recogniser::Bootstrap(const Dataset& dataset) {
  const DatasetInfo& info = dataset.info();
  Bootstrap([&](int f) { return dataset.LoadFrame(f); }, info.first_frame, info.num_frames,
            [&](int k) { return dataset.LoadBackgroundFrame(k); }, dataset.NumBackgroundFrames());
}

std::vector<PersonView> Recogniser::MakeViews(const PersonBlob& blob) const {
  std::vector<PersonView> views;
  for (std::size_t v = 0; v < blob.crops.size(); ++v) {
    const ViewCrop& c = blob.crops[v];
    if (!c.visible || c.scaled_roi.empty()) continue;
    PersonView pv;
    pv.camera_index = static_cast<int>(v);
    pv.camera = &calibration_.cameras[v];
    pv.scale = c.scale;
    pv.features = exemplar::ComputeViewFeatures(c.grey, c.mask, c.scaled_roi, config_.features);
    pv.colour = c.colour;
    views.push_back(std::move(pv));
  }
  return views;
}

PersonFrame Recogniser::MakePersonFrame(int frame, std::vector<PersonView> views, const PersonBlob& blob) const {
  PersonFrame f;
  f.frame = frame;
  f.views = std::move(views);
  f.shape = &model_->shape;
  f.tree = model_->tree.get();
  f.pose_space = model_->pose_space.get();
  f.leaf_dts = model_->leaf_dts.get();
  f.match_likelihoods = model_->match ? &*model_->match : nullptr;
  f.selection_likelihoods = model_->selection ? &*model_->selection : nullptr;
  f.render_likelihoods = model_->has_render_classes ? &model_->likelihoods : nullptr;
  f.render_ratio = model_->has_render_classes ? &model_->render_ratio : nullptr;
  f.render_prior_target = model_->render_prior_target;
  f.foot_point = blob.foot_point;
  f.torso_cut_height = config_.preprocess.blobs.torso_cut_height;
  return f;
}

std::vector<Hypothesis> Recogniser::RecognisePerson(const PersonFrame& frame, StageTimings* t,
                                                    const StageObserver& observer, int person) const {
  auto notify = [&](const char* stage, const std::vector<Hypothesis>& h) {
    if (observer) observer(stage, person, h);
  };
  auto t0 = Clock::now();
  // Positions come from the exemplar verifier's triangulation.
  std::vector<Hypothesis> hyps = generator_->Generate(frame);
  t->matching_selection += Since(t0);
  if (const auto* g = dynamic_cast<const ExemplarHypothesisGenerator*>(generator_.get())) {
    for (const exemplar::MatchStats& m : g->last_stats()) t->match += m;
    t->selection += g->last_selection_stats();
  }
  notify("selection", hyps);
  if (frame.views.size() < 2) return hyps;
  t0 = Clock::now();
  exemplar_verifier_->Verify(frame, &hyps);
  t->exemplar_verification += Since(t0);
  if (const auto* v = dynamic_cast<const ExemplarVerifier*>(exemplar_verifier_.get()))
    t->epipolar += v->last_search_stats();
  notify("exemplar_verification", hyps);
  t0 = Clock::now();
  render_->Verify(frame, &hyps);
  t->rendering += Since(t0);
  notify("rendering_verification", hyps);
  if (optimiser_->optimizer && !hyps.empty()) {
    t0 = Clock::now();
    const int k = std::min<int>(config_.optimise_top, static_cast<int>(hyps.size()));
    std::vector<sq::UpperBodyPose> poses;
    for (int i = 0; i < k; ++i) poses.push_back(hyps[i].pose);
    poses = OptimisePoses(frame, poses);
    std::vector<Hypothesis> optimised(hyps.begin(), hyps.begin() + k);
    for (int i = 0; i < k; ++i) {
      optimised[i].pose = poses[i];
      optimised[i].optimised = true;
      FillLocations(*frame.shape, &optimised[i]);
    }
    // Re-score the optimised ones with (M4) and re-rank with the rest.
    std::vector<Hypothesis> rescored = optimised;
    render_->Verify(frame, &rescored);
    hyps.insert(hyps.end(), rescored.begin(), rescored.end());
    RankAndSuppress(&hyps, 0.0, 0);
    t->optimisation += Since(t0);
    notify("local_optimisation", hyps);
  }
  return hyps;
}

std::vector<Hypothesis> Recogniser::VerifyPoses(const PersonFrame& frame,
                                                const std::vector<sq::UpperBodyPose>& poses) const {
  std::vector<Hypothesis> hyps(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    hyps[i].pose = poses[i];
    hyps[i].source_view = -1;
    FillLocations(*frame.shape, &hyps[i]);
  }
  if (!hyps.empty()) render_->Verify(frame, &hyps);
  return hyps;
}

std::vector<sq::UpperBodyPose> Recogniser::OptimisePoses(const PersonFrame& frame,
                                                         const std::vector<sq::UpperBodyPose>& poses) const {
  if (!optimiser_->optimizer || poses.empty()) return poses;
  const std::vector<adapt::DistanceMap> views = DistanceMaps(frame);
  const auto results = optimiser_->optimizer->OptimizeMany(poses, views);
  std::vector<sq::UpperBodyPose> out;
  out.reserve(results.size());
  for (const auto& r : results) out.push_back(r.pose);
  if (config_.optimise_twins) {
    // The twins of the inputs, so that both are optimised alike from
    // equally good starts (a twin of an optimised pose would start nearer
    // its optimum and win more often than it should).
    std::vector<sq::UpperBodyPose> twins;
    twins.reserve(poses.size());
    for (const sq::UpperBodyPose& p : poses) twins.push_back(tracking::TurnedTwin(model_->shape, p));
    const auto turned = optimiser_->optimizer->OptimizeMany(twins, views);
    for (std::size_t i = 0; i < out.size(); ++i)
      if (turned[i].energy_after < results[i].energy_after) out[i] = turned[i].pose;
  }
  return out;
}

void Recogniser::SetGenerator(std::unique_ptr<HypothesisGenerator> generator) {
  generator_ = generator ? std::move(generator) : std::make_unique<ExemplarHypothesisGenerator>(config_.generator);
}

void Recogniser::SetExemplarVerifier(std::unique_ptr<Verifier> verifier) {
  exemplar_verifier_ = verifier ? std::move(verifier) : std::make_unique<ExemplarVerifier>(config_.exemplar_verifier);
}

FrameResult Recogniser::RecogniseFrame(int frame, FramePreprocessing pre, const StageObserver& observer,
                                       const PersonHook& hook) {
  FrameResult result;
  result.frame = frame;
  result.seconds.preprocess = pre.seconds.total;
  for (std::size_t b = 0; b < pre.blobs.size(); ++b) {
    auto t0 = Clock::now();
    std::vector<PersonView> views = MakeViews(pre.blobs[b]);
    result.seconds.features += Since(t0);
    if (views.empty()) continue;
    const PersonFrame pf = MakePersonFrame(frame, std::move(views), pre.blobs[b]);
    PersonResult person;
    person.ranked = RecognisePerson(pf, &result.seconds, observer, static_cast<int>(b));
    person.blob_index = static_cast<int>(b);
    person.blob.foot_point = pre.blobs[b].foot_point;
    if (hook) {
      const auto t1 = Clock::now();
      hook(pf, &person);
      result.seconds.tracking += Since(t1);
    }
    person.blob = pre.blobs[b];
    person.blob.masks.clear();
    person.blob.crops.clear();
    person.blob.voxels.clear();
    result.people.push_back(std::move(person));
  }
  const StageTimings& s = result.seconds;
  result.seconds.total = s.preprocess + s.features + s.matching_selection + s.exemplar_verification + s.rendering +
                         s.optimisation + s.tracking;
  return result;
}

FramePreprocessing Recogniser::Preprocess(int frame, const std::vector<cv::Mat>& images) {
  return preprocessor_->Process(frame, images);
}

FramePreprocessing Recogniser::PreprocessWithMasks(int frame, const std::vector<cv::Mat>& images,
                                                   const std::vector<cv::Mat>& masks) {
  return preprocessor_->ProcessMasks(frame, images, masks);
}

FrameResult Recogniser::Process(int frame, const std::vector<cv::Mat>& images, const StageObserver& observer,
                                const PersonHook& hook) {
  return RecogniseFrame(frame, preprocessor_->Process(frame, images), observer, hook);
}

FrameResult Recogniser::ProcessWithMasks(int frame, const std::vector<cv::Mat>& images,
                                         const std::vector<cv::Mat>& masks, const StageObserver& observer,
                                         const PersonHook& hook) {
  return RecogniseFrame(frame, preprocessor_->ProcessMasks(frame, images, masks), observer, hook);
}

// ---------------------------------------------------------------------------

const PersonRecord* NearestTruth(const FrameRecord& truth, const Eigen::Vector3d& foot_point, double radius) {
  const PersonRecord* best = nullptr;
  double best_d = radius;
  for (const PersonRecord& p : truth.people) {
    const double d = (p.position.head<2>() - foot_point.head<2>()).norm();
    if (d < best_d) best_d = d, best = &p;
  }
  return best;
}

PersonRecord ToRecord(int id, const sq::BodyShape& shape, const std::vector<Hypothesis>& ranked, int candidates) {
  if (ranked.empty()) throw std::invalid_argument("ToRecord: no hypothesis");
  const Hypothesis& best = ranked.front();
  const sq::FullBodyPose full = best.pose.ToFullBody();
  PersonRecord r = PersonRecord::FromModel(id, full, sq::PoseBody(shape, full));
  r.pose_dim = sq::kUpperBodyPoseDim;
  r.score = best.log_score;
  const int n = std::min<int>(candidates, static_cast<int>(ranked.size()) - 1);
  if (n <= 0) return r;
  // Probabilities over the written list: exp(score - max) normalised (a
  // score of -infinity gets 0).
  double z = 0;
  std::vector<double> w(n + 1, 0.0);
  for (int k = 0; k <= n; ++k) {
    if (std::isfinite(ranked[k].log_score)) w[k] = std::exp(ranked[k].log_score - best.log_score);
    z += w[k];
  }
  const bool normalisable = std::isfinite(best.log_score) && z > 0;
  if (normalisable) r.probability = w[0] / z;
  for (int k = 1; k <= n; ++k) {
    const Hypothesis& h = ranked[k];
    CandidateRecord c;
    c.full_pose = h.pose.ToFullBody();
    c.pose_dim = sq::kUpperBodyPoseDim;
    c.position = h.pose.position();
    c.locations = sq::PoseBody(shape, c.full_pose).locations;
    c.has_locations = true;
    c.score = std::isfinite(h.log_score) ? h.log_score : std::numeric_limits<double>::lowest();
    if (normalisable) c.probability = w[k] / z;
    if (h.trajectory_rank >= 0) c.trajectory_rank = h.trajectory_rank;
    r.candidates.push_back(c);
  }
  return r;
}

RunOptions::Mode RunModeFromName(const std::string& name) {
  if (name == "single") return RunOptions::Mode::kSingle;
  if (name == "track") return RunOptions::Mode::kTrack;
  throw std::invalid_argument("unknown run mode \"" + name + "\" (expected single or track)");
}

void StageReport::Add(const std::string& stage, const std::vector<Hypothesis>& ranked, const sq::BodyShape& shape,
                      const sq::UpperBodyPose& truth) {
  if (std::find(stages.begin(), stages.end(), stage) == stages.end()) stages.push_back(stage);
  auto& s = sum[stage];
  s.resize(k.size(), 0.0);
  const int kmax = k.empty() ? 0 : *std::max_element(k.begin(), k.end());
  const sq::PosedBody gt = sq::PoseBody(shape, truth);
  const bool root_aligned = stage == "selection";
  double best = std::numeric_limits<double>::infinity();
  std::vector<double> best_at(k.size(), std::numeric_limits<double>::infinity());
  for (int i = 0; i < std::min<int>(kmax, static_cast<int>(ranked.size())); ++i) {
    sq::UpperBodyPose p = ranked[i].pose;
    if (root_aligned) p.set_position(truth.position());
    best = std::min(best, sq::PoseDistance(sq::PoseBody(shape, p), gt));
    for (std::size_t j = 0; j < k.size(); ++j)
      if (i + 1 <= k[j]) best_at[j] = best;
  }
  // An empty list (or fewer than K) keeps the best so far; no hypothesis
  // at all counts as 1 m.
  for (std::size_t j = 0; j < k.size(); ++j) {
    double v = best_at[j];
    if (!std::isfinite(v)) v = std::isfinite(best) ? best : 1.0;
    s[j] += v;
  }
  const int n = ++count[stage];
  mean_hypotheses[stage] += (static_cast<double>(ranked.size()) - mean_hypotheses[stage]) / n;
}

std::string StageReport::ToTable() const {
  std::ostringstream o;
  o << "best of top K after each stage, mean over person-frames (cm):\n| stage | hypotheses |";
  for (int kk : k) o << " K=" << kk << " |";
  o << "\n|---|---|";
  for (std::size_t j = 0; j < k.size(); ++j) o << "---|";
  o << "\n";
  for (const auto& st : stages) {
    const int n = count.at(st);
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.0f", mean_hypotheses.at(st));
    o << "| " << st << " | " << buf << " |";
    for (std::size_t j = 0; j < k.size(); ++j) {
      std::snprintf(buf, sizeof buf, " %.1f |", 100.0 * sum.at(st)[j] / n);
      o << buf;
    }
    o << "\n";
  }
  return o.str();
}

std::string OnlineAdaptationTable(const std::vector<OnlineAdaptationStep>& steps) {
  std::ostringstream s;
  s << "on-line adaptation (" << steps.size() << " checks):\n";
  for (const OnlineAdaptationStep& a : steps) {
    char b[64];
    std::snprintf(b, sizeof b, "  after frame %d (%.1f s): ", a.frame, a.seconds);
    s << b << (a.adapted ? "adapted on frames" : a.note.c_str());
    if (a.adapted)
      for (int f : a.selected_frames) s << " " << f;
    if (a.vertex_error_cm) {
      std::snprintf(b, sizeof b, "; model vertex error to the subject %.2f cm", *a.vertex_error_cm);
      s << b;
    }
    s << "\n";
  }
  return s.str();
}

bool OnlineAdaptationOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (start < 2) return fail("start must be >= 2, got " + std::to_string(start));
  if (every < 1) return fail("every must be >= 1, got " + std::to_string(every));
  if (frames < 1) return fail("frames must be >= 1, got " + std::to_string(frames));
  if (max_candidate_frames < 0) return fail("max_candidate_frames must be >= 0");
  if (!(max_crowded_share >= 0 && max_crowded_share <= 1)) return fail("max_crowded_share must be in [0, 1]");
  return true;
}

std::string RunSummary::ToString() const {
  std::ostringstream s;
  s << frames << " frames, " << people_records << " person records\n" << seconds.ToTable(frames);
  if (frames_without_person > 0) {
    s << frames_without_person << " frame(s) without a person blob";
    for (const std::string& n : notes) s << "\n  " << n;
    if (frames_without_person > static_cast<int>(notes.size())) s << "\n  ...";
    s << "\n";
  }
  if (!adaptations.empty()) s << OnlineAdaptationTable(adaptations);
  return s.str();
}

namespace {

// One tracked person: a SequenceTracker and the blob it follows.
struct TrackedPerson {
  int id = 0;
  std::unique_ptr<SequenceTracker> tracker;
  std::unique_ptr<SequenceTracker> detections_only;  // RunOptions::detections_only_out
  Eigen::Vector3d foot = Eigen::Vector3d::Zero();
  int last_frame = -1;
  std::vector<sq::UpperBodyPose> predictions;  // for last_frame + 1
};

// The records of one output file, rewritten (atomically) after every frame.
class RecordSink {
 public:
  explicit RecordSink(std::filesystem::path path) : path_(std::move(path)) {}
  void Add(FrameRecord record) {
    index_[record.frame] = records_.size();
    records_.push_back(std::move(record));
  }
  // Replaces the pose of person `person.id` of an already added frame (its
  // candidates and probability kept), or adds the person.
  void Put(int frame, PersonRecord person) {
    const auto it = index_.find(frame);
    if (it == index_.end()) return;
    for (PersonRecord& p : records_[it->second].people)
      if (p.id == person.id) {
        person.candidates = std::move(p.candidates);
        person.probability = p.probability;
        p = std::move(person);
        return;
      }
    records_[it->second].people.push_back(std::move(person));
  }
  void Write() const {
    if (!path_.empty()) WriteFrameRecords(path_, records_);
  }
  bool enabled() const { return !path_.empty(); }
  const std::vector<FrameRecord>& records() const { return records_; }

 private:
  std::filesystem::path path_;
  std::vector<FrameRecord> records_;
  std::map<int, std::size_t> index_;
};

// One tracker's output of a frame into its sink: the frame's record was
// added already; the delayed decision replaces frame t - delay.
void PutDelayed(const TrackerOutput& out, int id, int frame, const sq::BodyShape& shape, RecordSink* sink) {
  if (out.delayed && out.delayed->first != frame)
    sink->Put(out.delayed->first, ToRecord(id, shape, {out.delayed->second}, 0));
}

// The on-line shape adaptation of a run (OnlineAdaptationOptions).
class OnlineAdapter {
 public:
  OnlineAdapter(const Dataset& dataset, const RecognitionModel& base, const OnlineAdaptationOptions& options,
                bool use_true_masks)
      : dataset_(dataset), base_(base), options_(options), use_true_masks_(use_true_masks),
        subject_(SubjectShapeOfPerson(dataset, 0)) {}

  bool Due(int frames_done) const {
    return frames_done >= options_.start && (frames_done - options_.start) % options_.every == 0;
  }

  // Selects frames among `records` and adapts when the selection changed:
  // the model to recognise with from now on, or null (no change). Fills
  // *step (except frame and seconds).
  const RecognitionModel* Step(const std::vector<FrameRecord>& records, OnlineAdaptationStep* step) {
    const RecognitionModel* result = nullptr;
    const double crowded_share = CrowdedShare(records);
    const std::vector<FrameRecord> person = DominantPersonRecords(records);
    if (static_cast<int>(person.size()) < std::min(options_.frames, 2)) {
      step->note = "too few frames with the person (" + std::to_string(person.size()) + ")";
    } else if (crowded_share > options_.max_crowded_share) {
      char b[96];
      std::snprintf(b, sizeof b, "%.0f %% of the frames hold several people", 100 * crowded_share);
      step->note = b;
    } else {
      AdaptOptions ao;
      ao.initial_shape = base_.shape;
      ao.person_id = 0;
      ao.max_candidate_frames = options_.max_candidate_frames;
      ao.selection.method = options_.selection;
      ao.selection.num_frames = options_.frames;
      ao.selection.seed = options_.seed;
      ao.shape.seed = options_.seed;
      ao.unchanged_selection = selection_;
      ao.twins = options_.twins;
      ao.poses_source = "the frames recovered so far";
      AdaptResult r;
      try {
        if (!observations_) {
          AdaptationFrameOptions frame_options;
          frame_options.use_true_masks = use_true_masks_;
          observations_ = std::make_unique<AdaptationObservations>(dataset_, base_.shape, frame_options);
        }
        r = AdaptDatasetShape(*observations_, person, ao);
      } catch (const std::exception& e) {
        // The run goes on with the shape in use (e.g. a recovered pose
        // that no camera sees, an unreadable image).
        step->note = std::string("adaptation failed: ") + e.what();
        return nullptr;
      }
      step->selected_frames = r.selected_frames;
      if (!r.adapted) {
        step->note = "the selection did not change";
      } else {
        adapt::TreeAdaptationOptions tree_options;
        tree_options.method = adapt::TreeAdaptationOptions::Method::kRerender;
        tree_options.check_nodes = 0;
        previous_ = std::move(current_);
        current_ = std::make_unique<RecognitionModel>(AdaptRecognitionModel(base_, r.shape, tree_options));
        selection_ = r.selected_frames;
        step->adapted = true;
        result = current_.get();
      }
    }
    const sq::BodyShape& in_use = current_ ? current_->shape : base_.shape;
    if (subject_) step->vertex_error_cm = 100 * sq::ModelVertexError(in_use, *subject_);
    return result;
  }

  const sq::BodyShape* adapted_shape() const { return current_ ? &current_->shape : nullptr; }

 private:
  const Dataset& dataset_;
  const RecognitionModel& base_;
  OnlineAdaptationOptions options_;
  bool use_true_masks_;
  std::optional<sq::BodyShape> subject_;
  std::vector<int> selection_;
  // Kept between checks: most candidate frames and their poses recur.
  std::unique_ptr<AdaptationObservations> observations_;
  // The model in use, and the one before it (alive until the recogniser
  // has switched).
  std::unique_ptr<RecognitionModel> current_, previous_;
};

// Blob b of this frame -> its track: the nearest track (foot points on the
// ground) seen in the previous frame within `radius`, each track used once
// (greedy by distance); otherwise a new track.
std::vector<int> AssignTracks(const std::vector<Eigen::Vector3d>& feet, int frame, double radius,
                              std::vector<TrackedPerson>* tracks, const sq::BodyShape& shape,
                              const TrackerOptions& options, bool with_detections_only) {
  std::vector<std::tuple<double, int, int>> pairs;
  for (std::size_t b = 0; b < feet.size(); ++b)
    for (std::size_t t = 0; t < tracks->size(); ++t) {
      const TrackedPerson& tr = (*tracks)[t];
      if (tr.last_frame != frame - 1) continue;
      const double d = (tr.foot.head<2>() - feet[b].head<2>()).norm();
      if (d < radius) pairs.emplace_back(d, static_cast<int>(b), static_cast<int>(t));
    }
  std::sort(pairs.begin(), pairs.end());
  std::vector<int> of_blob(feet.size(), -1);
  std::vector<char> used(tracks->size(), 0);
  for (const auto& [d, b, t] : pairs) {
    if (of_blob[b] >= 0 || used[t]) continue;
    of_blob[b] = t;
    used[t] = 1;
  }
  for (std::size_t b = 0; b < feet.size(); ++b) {
    if (of_blob[b] >= 0) continue;
    TrackedPerson tr;
    tr.id = 0;
    for (const TrackedPerson& o : *tracks) tr.id = std::max(tr.id, o.id + 1);
    tr.tracker = std::make_unique<SequenceTracker>(shape, options);
    if (with_detections_only) {
      TrackerOptions det = options;
      det.predictions = 0;
      tr.detections_only = std::make_unique<SequenceTracker>(shape, det);
    }
    tracks->push_back(std::move(tr));
    of_blob[b] = static_cast<int>(tracks->size()) - 1;
  }
  return of_blob;
}

}  // namespace

std::pair<int, int> RunFrameRange(const DatasetInfo& info, int first_frame, int num_frames, const std::string& who) {
  const int end = info.first_frame + info.num_frames;
  const int first = first_frame >= 0 ? first_frame : info.first_frame;
  if (first < info.first_frame || first >= end)
    throw std::invalid_argument(who + ": first frame " + std::to_string(first) + " is outside the dataset (" +
                                std::to_string(info.first_frame) + ".." + std::to_string(end - 1) + ")");
  return {first, num_frames >= 0 ? std::min(first + num_frames, end) : end};
}

FramePreprocessing PreprocessDatasetFrame(Recogniser& recogniser, const Dataset& dataset, int frame,
                                          const std::vector<cv::Mat>& images, bool use_true_masks) {
  if (!use_true_masks) return recogniser.Preprocess(frame, images);
  std::vector<cv::Mat> masks;
  for (int c = 0; c < dataset.NumCameras(); ++c) masks.push_back(dataset.LoadMask(c, frame));
  return recogniser.PreprocessWithMasks(frame, images, masks);
}

RunSummary RunDataset(const Dataset& dataset, const RecognitionModel& model, const RunOptions& options,
                      const std::function<void(int, int)>& progress) {
  if (options.out.empty()) throw std::invalid_argument("RunDataset: no output path");
  const auto [first, last_excl] = RunFrameRange(dataset.info(), options.first_frame, options.num_frames, "RunDataset");
  if (options.frame_step < 1) throw std::invalid_argument("RunDataset: frame_step must be >= 1");
  const bool track = options.mode == RunOptions::Mode::kTrack;
  if (track && options.frame_step != 1)
    throw std::invalid_argument("RunDataset: tracking needs every frame (frame step " +
                                std::to_string(options.frame_step) + "); use the single-frame mode to skip frames");
  TrackerOptions tracker_options = options.config.tracker;
  if (!options.predictions) tracker_options.predictions = 0;
  if (track) {
    std::string why;
    if (!tracker_options.IsValid(&why)) throw std::invalid_argument("RunDataset: tracker options: " + why);
  }
  const OnlineAdaptationOptions& online_options = options.online_adaptation;
  if (online_options.enabled) {
    std::string why;
    if (!online_options.IsValid(&why)) throw std::invalid_argument("RunDataset: on-line adaptation: " + why);
  }
  PipelineConfig config = options.config;
  const bool use_texture = options.texture && model.has_texture_classes;
  if (use_texture) config.preprocess.keep_colour_crop = true;
  Recogniser rec(model, dataset.calibration(), config);
  const TextureCueOptions& texture_options = config.texture;
  std::shared_ptr<TextureCue> texture;
  if (use_texture) {
    texture = std::make_shared<TextureCue>(model.shape, texture_options);
    texture->SetClasses(model.likelihoods);
    rec.render_verifier().AddCue(texture);
  }
  const auto load = [&](int f) { return dataset.LoadFrame(f); };
  if (!options.use_true_masks) rec.Bootstrap(dataset);
  RunSummary summary;
  summary.texture = use_texture;
  summary.stages.k = options.stage_report_k;
  std::vector<FrameRecord> gt;
  if (!options.stage_report_k.empty()) gt = dataset.LoadGroundTruth();
  std::optional<OnlineAdapter> online;
  if (online_options.enabled) online.emplace(dataset, model, online_options, options.use_true_masks);
  const RecognitionModel* active = &model;  // the model in use (on-line adaptation replaces it)
  RecordSink sink(options.out);
  const bool det_only = track && !options.detections_only_out.empty();
  RecordSink det_sink(det_only ? options.detections_only_out : std::filesystem::path());
  std::vector<TrackedPerson> tracks;
  const int total = last_excl - first;
  for (int f = first; f < last_excl; ++f) {
    const std::vector<cv::Mat> images = load(f);
    if ((f - first) % options.frame_step != 0) {
      // Keep the background model learning on the frames not recovered.
      if (!options.use_true_masks) rec.Preprocess(f, images);
      continue;
    }
    // Stage report: the truth nearest to the person's blob.
    const FrameRecord* truth = nullptr;
    for (const FrameRecord& r : gt)
      if (r.frame == f) truth = &r;
    std::vector<std::pair<std::string, std::vector<Hypothesis>>> stage_lists;
    std::vector<int> stage_person;
    StageObserver observer;
    if (truth) {
      observer = [&](const std::string& stage, int person, const std::vector<Hypothesis>& h) {
        stage_lists.emplace_back(stage, h);
        stage_person.push_back(person);
      };
    }
    FramePreprocessing pre = PreprocessDatasetFrame(rec, dataset, f, images, options.use_true_masks);
    if (!options.masks_out.empty()) {
      char name[32];
      std::snprintf(name, sizeof(name), "frame_%06d.png", f);
      WriteImageFile(options.masks_out / name, DrawPreprocessingOverlay(images, pre));
    }
    if (pre.blobs.empty()) {
      if (++summary.frames_without_person <= 5)
        summary.notes.push_back("frame " + std::to_string(f) + ": no person blob (" + pre.blob_stats.ToString() +
                                "; " + std::to_string(pre.occupied_voxels) + " occupied voxels)");
    }
    // Temporal integration per person (blob -> track by the foot point).
    std::vector<int> track_of_blob;
    std::vector<TrackerOutput> outputs(pre.blobs.size());      // per blob
    std::vector<TrackerOutput> det_outputs(pre.blobs.size());  // per blob, detections only
    PersonHook hook;
    if (track) {
      std::vector<Eigen::Vector3d> feet;
      for (const PersonBlob& b : pre.blobs) feet.push_back(b.foot_point);
      track_of_blob = AssignTracks(feet, f, 0.75, &tracks, active->shape, tracker_options, det_only);
      hook = [&](const PersonFrame& frame, PersonResult* result) {
        const int blob = result->blob_index;
        const int person = blob;  // the observer's person index (as in RecognisePerson)
        TrackedPerson& tr = tracks[track_of_blob[blob]];
        std::vector<Hypothesis> predicted;
        if (tr.last_frame == f - 1 && !tr.predictions.empty()) predicted = rec.VerifyPoses(frame, tr.predictions);
        if (observer && !predicted.empty()) observer("predictions", person, predicted);
        if (tr.detections_only) det_outputs[blob] = tr.detections_only->AddFrame(f, result->ranked, {});
        // The cascade's own list, for a texture learned facing the motion.
        std::vector<Hypothesis> detected;
        if (texture && texture_options.orientation_speed > 0) detected = result->ranked;
        TrackerOutput out = tr.tracker->AddFrame(f, result->ranked, std::move(predicted));
        tr.foot = result->blob.foot_point;
        tr.last_frame = f;
        tr.predictions = tracker_options.predictions > 0 ? tr.tracker->Predict() : std::vector<sq::UpperBodyPose>{};
        if (out.has_pose) {
          result->ranked = out.ranked;
          if (observer) observer("tracking", person, result->ranked);
        }
        outputs[blob] = std::move(out);
        // Texture (adapt.md A4): learned from the best trajectory's state,
        // or while the person moves, from the best state facing the motion.
        if (texture && !result->ranked.empty()) {
          const Hypothesis* learn = &result->ranked.front();
          const std::optional<Eigen::Vector3d> motion =
              texture_options.orientation_speed > 0 ? tr.tracker->BestMotion(texture_options.orientation_frames)
                                                    : std::nullopt;
          if (motion && motion->norm() >= texture_options.orientation_speed * texture_options.orientation_frames) {
            for (Hypothesis& h : result->ranked) FillLocations(active->shape, &h);
            for (Hypothesis& h : detected) FillLocations(active->shape, &h);
            learn = TexturePoseFacingMotion({&result->ranked, &detected}, *learn, *motion,
                                            texture_options.orientation_max_angle_deg);
          }
          if (learn) texture->Learn(frame, learn->pose);
        }
      };
    } else if (texture) {
      hook = [&](const PersonFrame& frame, PersonResult* result) {
        if (!result->ranked.empty()) texture->Learn(frame, result->ranked.front().pose);
      };
    }
    const std::size_t pre_blob_count = pre.blobs.size();
    const FrameResult fr = rec.RecogniseFrame(f, std::move(pre), observer, hook);
    for (std::size_t i = 0; i < stage_lists.size(); ++i) {
      // The observer's person index is the blob index.
      const PersonResult* person = nullptr;
      for (const PersonResult& pr : fr.people)
        if (pr.blob_index == stage_person[i]) person = &pr;
      if (!person) continue;
      const PersonRecord* best = NearestTruth(*truth, person->blob.foot_point);
      if (!best) continue;
      summary.stages.Add(stage_lists[i].first, stage_lists[i].second, active->shape,
                         sq::UpperBodyPose(best->full_pose.vector().head<sq::kUpperBodyPoseDim>()));
    }
    FrameRecord record, det_record;
    record.frame = det_record.frame = f;
    for (std::size_t p = 0; p < fr.people.size(); ++p) {
      if (fr.people[p].ranked.empty()) continue;
      int id = static_cast<int>(p);
      if (track) {
        const int blob = fr.people[p].blob_index;
        id = tracks[track_of_blob[blob]].id;
        if (det_only && det_outputs[blob].has_pose)
          det_record.people.push_back(ToRecord(id, active->shape, det_outputs[blob].ranked, options.candidates));
      }
      record.people.push_back(ToRecord(id, active->shape, fr.people[p].ranked, options.candidates));
    }
    summary.people_records += static_cast<int>(record.people.size());
    sink.Add(std::move(record));
    if (det_only) det_sink.Add(std::move(det_record));
    if (track && options.delayed_output) {
      for (std::size_t b = 0; b < pre_blob_count; ++b) {
        if (track_of_blob.empty() || track_of_blob[b] < 0) continue;
        const int id = tracks[track_of_blob[b]].id;
        PutDelayed(outputs[b], id, f, active->shape, &sink);
        if (det_only) PutDelayed(det_outputs[b], id, f, active->shape, &det_sink);
      }
    }
    summary.seconds += fr.seconds;
    ++summary.frames;
    // Rewritten after every frame (atomically), so an interrupted run keeps
    // the frames done.
    sink.Write();
    det_sink.Write();
    if (online && online->Due(summary.frames)) {
      OnlineAdaptationStep step;
      step.frame = f;
      const auto t0 = std::chrono::steady_clock::now();
      if (const RecognitionModel* next = online->Step(sink.records(), &step)) {
        rec.SetModel(*next);
        for (TrackedPerson& tr : tracks) {
          tr.tracker->SetShape(next->shape);
          if (tr.detections_only) tr.detections_only->SetShape(next->shape);
        }
        if (texture) texture->SetShape(next->shape);
        active = next;
      }
      step.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      summary.seconds.adaptation += step.seconds;
      summary.seconds.total += step.seconds;
      summary.adaptations.push_back(std::move(step));
    }
    if (progress) progress(f - first + 1, total);
  }
  if (track && options.delayed_output) {
    // The last frames: the final back-tracked path of every live track.
    for (const TrackedPerson& tr : tracks) {
      for (const auto& [frame, state] : tr.tracker->BestPath())
        sink.Put(frame, ToRecord(tr.id, active->shape, {state}, 0));
      if (tr.detections_only)
        for (const auto& [frame, state] : tr.detections_only->BestPath())
          det_sink.Put(frame, ToRecord(tr.id, active->shape, {state}, 0));
    }
    sink.Write();
    det_sink.Write();
  }
  summary.final_shape = active->shape;
  if (online && !online_options.shape_out.empty()) sq::WriteBodyShape(online_options.shape_out, active->shape);
  return summary;
}

}  // namespace mvpose
