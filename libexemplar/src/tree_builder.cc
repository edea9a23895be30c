#include "mvpose/exemplar/tree_builder.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/clustering.h"

namespace mvpose::exemplar {
namespace {

using Clock = std::chrono::steady_clock;
double SecondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// One rendered exemplar with its own distance transform.
struct Exemplar {
  std::uint64_t key = 0;
  std::vector<EdgePoint> points;
  OrientedDistanceTransform dt;
};

class ProgressSink {
 public:
  explicit ProgressSink(const BuildProgress& progress) : progress_(progress) {}
  void Report(const std::string& stage, std::int64_t done, std::int64_t total) {
    if (!progress_) return;
    std::lock_guard<std::mutex> lock(mutex_);
    progress_(stage, done, total);
  }

 private:
  const BuildProgress& progress_;
  std::mutex mutex_;
};

// Renders keys[i] for i in [0, n) in parallel, with DTs.
std::vector<Exemplar> RenderExemplars(const std::vector<std::uint64_t>& keys,
                                      const PoseSpace& space, const ExemplarRenderer& renderer,
                                      const TreeBuildOptions& options, ProgressSink* sink,
                                      const std::string& stage) {
  std::vector<Exemplar> out(keys.size());
  std::atomic<std::int64_t> done{0};
  const auto total = static_cast<std::int64_t>(keys.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, keys.size(), 16),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t i = r.begin(); i < r.end(); ++i) {
                        out[i].key = keys[i];
                        out[i].points = renderer.Render(space.PoseOf(keys[i]));
                        out[i].dt = ExemplarDistanceTransform(
                            out[i].points, options.view.orientation_bins,
                            options.orientation_tolerance_bins, options.dt_truncation,
                            options.dt_margin);
                      }
                      const auto d = done.fetch_add(static_cast<std::int64_t>(r.size())) +
                                     static_cast<std::int64_t>(r.size());
                      if (sink) sink->Report(stage, d, total);
                    });
  return out;
}

float Distance(const Exemplar& a, const Exemplar& b) {
  return ChamferBetween(a.points, a.dt, b.points, b.dt);
}

ClusteringOptions GroupOptions(const TreeBuildOptions& options, int n, int groups,
                               std::uint32_t seed) {
  ClusteringOptions c;
  c.target_groups = std::max(1, std::min(n, groups));
  const double target_size = static_cast<double>(n) / c.target_groups;
  c.min_group_size = std::max(1, static_cast<int>(std::floor(options.min_group_fraction * target_size)));
  c.max_group_size =
      std::max(c.min_group_size, static_cast<int>(std::ceil(options.max_group_fraction * target_size)));
  c.iterations = options.clustering_iterations;
  c.seed = seed;
  return c;
}

// Groups of `items` (indices into `dist`, an n x n matrix over all items)
// clustered among themselves.
Clustering ClusterSubset(const std::vector<int>& items, const std::vector<float>& dist, int n,
                         int groups, const TreeBuildOptions& options, std::uint32_t seed) {
  const int m = static_cast<int>(items.size());
  std::vector<float> sub(static_cast<std::size_t>(m) * static_cast<std::size_t>(m));
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j)
      sub[static_cast<std::size_t>(i) * m + j] =
          dist[static_cast<std::size_t>(items[i]) * n + items[j]];
  Clustering c = ClusterPartitional(m, sub, GroupOptions(options, m, groups, seed));
  for (auto& p : c.prototypes) p = items[p];
  for (auto& g : c.members)
    for (auto& x : g) x = items[x];
  return c;
}

// Levels 1 and 2 over the level-3 exemplars: returns, for each level-1
// group, its level-2 groups, each a list of level-3 indices; prototypes
// first in every list.
struct TopLevels {
  std::vector<int> level1_prototypes;                 // level-2 group indices
  std::vector<std::vector<int>> level1_children;      // level-2 group indices
  std::vector<int> level2_prototypes;                 // level-3 indices
  std::vector<std::vector<int>> level2_children;      // level-3 indices
};

TopLevels ClusterTopLevels(const std::vector<Exemplar>& level3, const TreeBuildOptions& options,
                           ProgressSink* sink) {
  const int n3 = static_cast<int>(level3.size());
  if (sink) sink->Report("top-level distances", 0, 1);
  const std::vector<float> dist =
      DistanceMatrix(n3, [&](int i, int j) { return Distance(level3[i], level3[j]); });
  if (sink) sink->Report("top-level distances", 1, 1);
  TopLevels top;
  std::vector<int> all(n3);
  std::iota(all.begin(), all.end(), 0);
  const int n2 = std::max(1, (n3 + options.branching / 2) / options.branching);
  const Clustering c2 = ClusterSubset(all, dist, n3, n2, options, options.seed);
  top.level2_prototypes = c2.prototypes;
  top.level2_children = c2.members;
  const int m2 = static_cast<int>(c2.prototypes.size());
  const int n1 = std::max(1, (m2 + options.branching / 2) / options.branching);
  const Clustering c1 = ClusterSubset(c2.prototypes, dist, n3, n1, options, options.seed + 1);
  // Map level-3 prototype indices back to level-2 group indices.
  std::vector<int> group_of_prototype(n3, -1);
  for (int g = 0; g < m2; ++g) group_of_prototype[c2.prototypes[g]] = g;
  for (std::size_t g = 0; g < c1.prototypes.size(); ++g) {
    top.level1_prototypes.push_back(group_of_prototype[c1.prototypes[g]]);
    std::vector<int> children;
    for (int x : c1.members[g]) children.push_back(group_of_prototype[x]);
    top.level1_children.push_back(std::move(children));
  }
  return top;
}

// Index of the nearest of `prototypes` to `e` by the forward chamfer
// d_uni(e, prototype): a pre-screen on every screen_stride-th point, then
// all points for the best screen_candidates. Only the prototypes' DTs are
// needed, so the millions of assigned exemplars never compute their own
// (the symmetric distance is used where groups are formed: clustering).
int NearestPrototype(const Exemplar& e, const std::vector<Exemplar>& prototypes,
                     const TreeBuildOptions& options, std::vector<std::pair<float, int>>* scratch) {
  const int k = static_cast<int>(prototypes.size());
  const int c = (options.screen_candidates <= 0 || options.screen_candidates >= k) ? k : options.screen_candidates;
  scratch->resize(static_cast<std::size_t>(k));
  const int stride = c == k ? 1 : options.screen_stride;
  for (int p = 0; p < k; ++p) (*scratch)[p] = {ChamferUni(e.points, stride, 0, 0, prototypes[p].dt), p};
  if (c == k) return std::min_element(scratch->begin(), scratch->end())->second;
  std::partial_sort(scratch->begin(), scratch->begin() + c, scratch->end());
  int best = (*scratch)[0].second;
  float best_d = std::numeric_limits<float>::infinity();
  for (int i = 0; i < c; ++i) {
    const int p = (*scratch)[i].second;
    const float d = ChamferUni(e.points, 1, 0, 0, prototypes[p].dt);
    if (d < best_d || (d == best_d && p < best)) best_d = d, best = p;
  }
  return best;
}

// The same restricted to the level-3 prototypes of the `groups` level-2
// groups whose prototypes match best (forward chamfer on every
// screen_stride-th point): a coarse-to-fine pre-screen through the top
// levels, as a matcher would descend them.
int NearestPrototypeByGroups(const Exemplar& e, const std::vector<Exemplar>& prototypes,
                             const std::vector<int>& group_prototypes,
                             const std::vector<std::vector<int>>& group_members, int groups,
                             const TreeBuildOptions& options, std::vector<std::pair<float, int>>* scratch) {
  const int g = static_cast<int>(group_prototypes.size());
  scratch->resize(static_cast<std::size_t>(g));
  for (int i = 0; i < g; ++i)
    (*scratch)[i] = {ChamferUni(e.points, options.screen_stride, 0, 0, prototypes[group_prototypes[i]].dt), i};
  const int keep = std::min(groups, g);
  std::partial_sort(scratch->begin(), scratch->begin() + keep, scratch->end());
  int best = -1;
  float best_d = std::numeric_limits<float>::infinity();
  for (int i = 0; i < keep; ++i) {
    for (int p : group_members[(*scratch)[i].second]) {
      const float d = ChamferUni(e.points, 1, 0, 0, prototypes[p].dt);
      if (d < best_d || (d == best_d && p < best)) best_d = d, best = p;
    }
  }
  return best;
}

// Medoid of `items` under `distance`.
template <typename DistanceFn>
int Medoid(const std::vector<int>& items, const DistanceFn& distance) {
  int best = items.front();
  double best_sum = std::numeric_limits<double>::infinity();
  for (int a : items) {
    double sum = 0;
    for (int b : items)
      if (a != b) sum += distance(a, b);
    if (sum < best_sum) best_sum = sum, best = a;
  }
  return best;
}

struct Leaf {
  int prototype = 0;  // index into the members of its level-3 node
  std::vector<int> members;
};

}  // namespace

TreeBuildOptions TreeBuildOptions::Preset(const std::string& name) {
  TreeBuildOptions o;
  o.preset = name;
  o.pose_space = PoseSpaceOptions::Preset(name);
  if (name == "tiny") {
    o.top_exemplars = 300;
    o.leaf_group_size = 6;
    o.view.pixels_per_metre = 60.0;
  } else if (name == "default") {
    o.top_exemplars = 2000;
    o.leaf_group_size = 12;
  } else if (name == "reference") {
    o.top_exemplars = 20000;
    o.leaf_group_size = 100;
  } else {
    throw std::invalid_argument("tree preset \"" + name +
                                "\" is unknown (expected tiny, default or reference)");
  }
  return o;
}

bool TreeBuildOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  std::string sub;
  if (!pose_space.IsValid(&sub)) return fail("pose space: " + sub);
  if (!view.IsValid(&sub)) return fail("exemplar view: " + sub);
  if (top_exemplars < 2) return fail("top_exemplars must be >= 2");
  if (branching < 2) return fail("branching must be >= 2");
  if (leaf_group_size < 1) return fail("leaf_group_size must be >= 1");
  if (!(min_group_fraction > 0 && min_group_fraction <= 1))
    return fail("min_group_fraction must be in (0, 1]");
  if (!(max_group_fraction >= 1)) return fail("max_group_fraction must be >= 1");
  if (orientation_tolerance_bins < 0 || orientation_tolerance_bins >= view.orientation_bins)
    return fail("orientation_tolerance_bins must be in [0, orientation bins)");
  if (!(dt_truncation > 0) || !std::isfinite(dt_truncation)) return fail("dt_truncation must be > 0");
  if (dt_margin < 0) return fail("dt_margin must be >= 0");
  if (screen_stride < 1) return fail("screen_stride must be >= 1");
  if (screen_groups < 0) return fail("screen_groups must be >= 0");
  if (max_cached_exemplars < 0) return fail("max_cached_exemplars must be >= 0");
  for (int s : subsample)
    if (s < 1) return fail("subsample values must be >= 1");
  if (clustering_iterations < 1) return fail("clustering_iterations must be >= 1");
  if (threads < 0) return fail("threads must be >= 0");
  return true;
}

std::string TreeBuildOptions::ToJson() const {
  nlohmann::json j;
  j["preset"] = preset;
  j["pose_space"] = nlohmann::json::parse(pose_space.ToJson());
  j["view"] = {{"pixels_per_metre", view.pixels_per_metre},
               {"elevation_deg", view.elevation_deg},
               {"orientation_bins", view.orientation_bins},
               {"mesh_spacing", view.mesh_spacing},
               {"blur_sigma", view.blur_sigma}};
  j["orientation_tolerance_bins"] = orientation_tolerance_bins;
  j["dt_truncation"] = dt_truncation;
  j["dt_margin"] = dt_margin;
  j["top_exemplars"] = top_exemplars;
  j["branching"] = branching;
  j["leaf_group_size"] = leaf_group_size;
  j["min_group_fraction"] = min_group_fraction;
  j["max_group_fraction"] = max_group_fraction;
  j["screen_stride"] = screen_stride;
  j["screen_candidates"] = screen_candidates;
  j["screen_groups"] = screen_groups;
  j["subsample"] = subsample;
  j["clustering_iterations"] = clustering_iterations;
  j["seed"] = seed;
  return j.dump();
}

TreeBuildOptions TreeBuildOptions::FromJson(std::string_view text, std::string_view source) {
  TreeBuildOptions o;
  try {
    const auto j = nlohmann::json::parse(text);
    o.preset = j.at("preset").get<std::string>();
    o.pose_space = PoseSpaceOptions::FromJson(j.at("pose_space").dump(), source);
    const auto& v = j.at("view");
    o.view.pixels_per_metre = v.at("pixels_per_metre").get<double>();
    o.view.elevation_deg = v.at("elevation_deg").get<double>();
    o.view.orientation_bins = v.at("orientation_bins").get<int>();
    o.view.mesh_spacing = v.at("mesh_spacing").get<double>();
    o.view.blur_sigma = v.value("blur_sigma", o.view.blur_sigma);
    o.orientation_tolerance_bins = j.at("orientation_tolerance_bins").get<int>();
    o.dt_truncation = j.at("dt_truncation").get<float>();
    o.dt_margin = j.at("dt_margin").get<int>();
    o.top_exemplars = j.at("top_exemplars").get<int>();
    o.branching = j.at("branching").get<int>();
    o.leaf_group_size = j.at("leaf_group_size").get<int>();
    o.min_group_fraction = j.at("min_group_fraction").get<double>();
    o.max_group_fraction = j.at("max_group_fraction").get<double>();
    o.screen_stride = j.at("screen_stride").get<int>();
    o.screen_candidates = j.at("screen_candidates").get<int>();
    o.screen_groups = j.value("screen_groups", 0);
    o.subsample = j.at("subsample").get<std::array<int, 4>>();
    o.clustering_iterations = j.at("clustering_iterations").get<int>();
    o.seed = j.at("seed").get<std::uint32_t>();
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(std::string(source) + ": tree build parameters: " + e.what());
  }
  std::string why;
  if (!o.IsValid(&why))
    throw std::runtime_error(std::string(source) + ": tree build parameters: " + why);
  return o;
}

std::string TreeBuildReport::ToString() const {
  std::ostringstream s;
  s << pose_space.ToString() << "\n";
  s << "tree: levels 1-4 hold " << nodes_per_level[0] << " / " << nodes_per_level[1] << " / "
    << nodes_per_level[2] << " / " << nodes_per_level[3] << " nodes; " << poses << " poses, "
    << mean_poses_per_leaf << " per leaf\n";
  s << "corrections: " << removed_empty_prototypes << " empty level-3 prototypes removed, "
    << replaced_prototypes << " replaced by the medoid of their leaves\n";
  s << "time: enumerate " << seconds_enumerate << " s, top levels " << seconds_top
    << " s, assignment " << seconds_assign << " s, sub-trees " << seconds_subtrees
    << " s, total " << seconds_total << " s";
  return s.str();
}

TreeBuildOptions BuildOptionsOf(const ExemplarTree& tree) {
  return TreeBuildOptions::FromJson(tree.build_parameters_json(), "tree build parameters");
}

TreeData BuildTree(const sq::BodyShape& shape, const TreeBuildOptions& options,
                   TreeBuildReport* report, const BuildProgress& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("tree build options: " + why);
  const auto t_start = Clock::now();
  TreeBuildReport rep;
  ProgressSink sink(progress);
  TreeData data;

  std::unique_ptr<tbb::global_control> threads;
  if (options.threads > 0)
    threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                    static_cast<std::size_t>(options.threads));

  const PoseSpace space(options.pose_space, shape);
  const ExemplarRenderer renderer(shape, options.view);

  // 1. Allowable poses.
  auto t0 = Clock::now();
  const std::vector<std::uint64_t> keys = space.EnumerateAllowable(
      &rep.pose_space, [&](std::uint64_t done, std::uint64_t total) {
        sink.Report("pose space", static_cast<std::int64_t>(done), static_cast<std::int64_t>(total));
      });
  rep.seconds_enumerate = SecondsSince(t0);
  if (keys.empty()) throw std::invalid_argument("tree build: the pose space has no allowable pose");

  // 2. Level 3 from N* coarse exemplars, then levels 2 and 1 by clustering.
  t0 = Clock::now();
  std::vector<std::uint64_t> coarse =
      space.CoarseAllowable(static_cast<std::uint64_t>(options.top_exemplars));
  if (coarse.size() < 2) coarse.assign(keys.begin(), keys.begin() + std::min<std::size_t>(keys.size(), 2));
  std::vector<Exemplar> level3 =
      RenderExemplars(coarse, space, renderer, options, &sink, "top exemplars");
  rep.seconds_top = SecondsSince(t0);

  // 3. Assign every allowable exemplar to its nearest level-3 prototype.
  t0 = Clock::now();
  std::vector<int> nearest(keys.size(), 0);
  // Pre-screen groups: the level-2 clustering of the coarse exemplars.
  TopLevels screen;
  if (options.screen_groups > 0) screen = ClusterTopLevels(level3, options, &sink);
  // Exemplar points are kept for the sub-tree pass when they fit in memory.
  const bool cache_points = keys.size() <= static_cast<std::size_t>(options.max_cached_exemplars);
  std::vector<std::vector<EdgePoint>> cached(cache_points ? keys.size() : 0);
  {
    std::atomic<std::int64_t> done{0};
    const auto total = static_cast<std::int64_t>(keys.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, keys.size(), 64),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        std::vector<std::pair<float, int>> scratch;
                        Exemplar e;
                        for (std::size_t i = r.begin(); i < r.end(); ++i) {
                          e.key = keys[i];
                          e.points = renderer.Render(space.PoseOf(keys[i]));
                          nearest[i] = options.screen_groups > 0
                                           ? NearestPrototypeByGroups(e, level3, screen.level2_prototypes,
                                                                      screen.level2_children, options.screen_groups,
                                                                      options, &scratch)
                                           : NearestPrototype(e, level3, options, &scratch);
                          if (cache_points) cached[i] = std::move(e.points);
                        }
                        const auto d = done.fetch_add(static_cast<std::int64_t>(r.size())) +
                                       static_cast<std::int64_t>(r.size());
                        sink.Report("assignment", d, total);
                      });
  }
  std::vector<std::vector<std::uint64_t>> assigned(level3.size());
  std::vector<std::vector<std::size_t>> assigned_index(level3.size());  // into keys
  for (std::size_t i = 0; i < keys.size(); ++i) {
    assigned[nearest[i]].push_back(keys[i]);
    assigned_index[nearest[i]].push_back(i);
  }
  // Correction: empty prototypes are removed.
  {
    std::vector<Exemplar> kept;
    std::vector<std::vector<std::uint64_t>> kept_assigned;
    std::vector<std::vector<std::size_t>> kept_index;
    for (std::size_t p = 0; p < level3.size(); ++p) {
      if (assigned[p].empty()) {
        ++rep.removed_empty_prototypes;
        continue;
      }
      kept.push_back(std::move(level3[p]));
      kept_assigned.push_back(std::move(assigned[p]));
      kept_index.push_back(std::move(assigned_index[p]));
    }
    level3 = std::move(kept);
    assigned = std::move(kept_assigned);
    assigned_index = std::move(kept_index);
  }
  rep.seconds_assign = SecondsSince(t0);

  // 4. Sub-trees: each level-3 node's exemplars clustered into leaves.
  t0 = Clock::now();
  const int n3 = static_cast<int>(level3.size());
  std::vector<std::vector<Exemplar>> leaf_exemplars(n3);      // the leaves' prototypes
  std::vector<std::vector<std::vector<std::uint64_t>>> leaf_poses(n3);
  {
    std::atomic<std::int64_t> done{0};
    tbb::parallel_for(0, n3, [&](int p) {
      std::vector<Exemplar> members;
      if (cache_points) {
        members.resize(assigned[p].size());
        for (std::size_t k = 0; k < members.size(); ++k) {
          members[k].key = assigned[p][k];
          members[k].points = std::move(cached[assigned_index[p][k]]);
          members[k].dt = ExemplarDistanceTransform(members[k].points, options.view.orientation_bins,
                                                    options.orientation_tolerance_bins, options.dt_truncation,
                                                    options.dt_margin);
        }
      } else {
        members = RenderExemplars(assigned[p], space, renderer, options, nullptr, "");
      }
      const int m = static_cast<int>(members.size());
      const int groups = std::max(1, (m + options.leaf_group_size / 2) / options.leaf_group_size);
      Clustering c;
      if (m == 1 || groups == 1) {
        c.members.emplace_back(m);
        std::iota(c.members[0].begin(), c.members[0].end(), 0);
        c.prototypes.push_back(Medoid(c.members[0], [&](int a, int b) {
          return Distance(members[a], members[b]);
        }));
      } else {
        const std::vector<float> dist = DistanceMatrix(
            m, [&](int a, int b) { return Distance(members[a], members[b]); });
        c = ClusterPartitional(m, dist,
                               GroupOptions(options, m, groups, options.seed + 7u + static_cast<std::uint32_t>(p)));
      }
      for (std::size_t g = 0; g < c.members.size(); ++g) {
        leaf_exemplars[p].push_back(members[c.prototypes[g]]);
        std::vector<std::uint64_t> poses;
        for (int x : c.members[g]) poses.push_back(members[x].key);
        std::sort(poses.begin(), poses.end());
        leaf_poses[p].push_back(std::move(poses));
      }
      sink.Report("sub-trees", done.fetch_add(1) + 1, n3);
    });
  }
  // Correction: a level-3 node becomes the medoid of its leaves' prototypes.
  for (int p = 0; p < n3; ++p) {
    std::vector<int> idx(leaf_exemplars[p].size());
    std::iota(idx.begin(), idx.end(), 0);
    const int med = Medoid(idx, [&](int a, int b) {
      return Distance(leaf_exemplars[p][a], leaf_exemplars[p][b]);
    });
    if (leaf_exemplars[p][med].key != level3[p].key) {
      level3[p] = leaf_exemplars[p][med];
      ++rep.replaced_prototypes;
    }
  }
  rep.seconds_subtrees = SecondsSince(t0);

  // Levels 1-2 clustered over the final level-3 exemplars.
  t0 = Clock::now();
  const TopLevels top = ClusterTopLevels(level3, options, &sink);
  rep.seconds_top += SecondsSince(t0);

  // 5. Assemble: nodes level by level, children contiguous.
  auto add_points = [&](const std::vector<EdgePoint>& pts, TreeNode* node) {
    node->first_point = static_cast<std::uint32_t>(data.points.size());
    node->num_points = static_cast<std::uint32_t>(pts.size());
    data.points.insert(data.points.end(), pts.begin(), pts.end());
  };
  data.build_parameters_json = options.ToJson();
  data.shape_hash = ShapeHash(shape);
  std::vector<TreeNode>& nodes = data.nodes;
  data.level_begin.push_back(0);
  // Level 1.
  const int n1 = static_cast<int>(top.level1_prototypes.size());
  for (int g = 0; g < n1; ++g) {
    TreeNode node;
    node.level = 1;
    node.top = static_cast<std::uint16_t>(g);
    const Exemplar& e = level3[top.level2_prototypes[top.level1_prototypes[g]]];
    node.prototype_key = e.key;
    add_points(e.points, &node);
    nodes.push_back(node);
  }
  data.level_begin.push_back(static_cast<std::uint32_t>(nodes.size()));
  // Level 2.
  std::vector<int> level2_group;  // level-2 node -> level-2 group
  for (int g = 0; g < n1; ++g) {
    nodes[g].first_child = static_cast<std::uint32_t>(nodes.size());
    nodes[g].num_children = static_cast<std::uint32_t>(top.level1_children[g].size());
    for (int g2 : top.level1_children[g]) {
      TreeNode node;
      node.level = 2;
      node.top = static_cast<std::uint16_t>(g);
      const Exemplar& e = level3[top.level2_prototypes[g2]];
      node.prototype_key = e.key;
      add_points(e.points, &node);
      nodes.push_back(node);
      level2_group.push_back(g2);
    }
  }
  data.level_begin.push_back(static_cast<std::uint32_t>(nodes.size()));
  // Level 3.
  std::vector<int> level3_index;
  for (std::size_t i = 0; i < level2_group.size(); ++i) {
    TreeNode& parent = nodes[data.level_begin[1] + i];
    parent.first_child = static_cast<std::uint32_t>(nodes.size());
    parent.num_children = static_cast<std::uint32_t>(top.level2_children[level2_group[i]].size());
    const std::uint16_t top_index = parent.top;
    for (int p : top.level2_children[level2_group[i]]) {
      TreeNode node;
      node.level = 3;
      node.top = top_index;
      node.prototype_key = level3[p].key;
      add_points(level3[p].points, &node);
      nodes.push_back(node);
      level3_index.push_back(p);
    }
  }
  data.level_begin.push_back(static_cast<std::uint32_t>(nodes.size()));
  // Level 4 (leaves).
  for (std::size_t i = 0; i < level3_index.size(); ++i) {
    const int p = level3_index[i];
    const std::size_t parent_index = data.level_begin[2] + i;
    nodes[parent_index].first_child = static_cast<std::uint32_t>(nodes.size());
    nodes[parent_index].num_children = static_cast<std::uint32_t>(leaf_exemplars[p].size());
    const std::uint16_t top_index = nodes[parent_index].top;
    for (std::size_t l = 0; l < leaf_exemplars[p].size(); ++l) {
      TreeNode node;
      node.level = 4;
      node.top = top_index;
      node.prototype_key = leaf_exemplars[p][l].key;
      add_points(leaf_exemplars[p][l].points, &node);
      node.first_pose = static_cast<std::uint32_t>(data.leaf_pose_keys.size());
      node.num_poses = static_cast<std::uint32_t>(leaf_poses[p][l].size());
      const auto leaf_index = static_cast<std::uint32_t>(nodes.size());
      for (std::uint64_t k : leaf_poses[p][l]) {
        data.leaf_pose_keys.push_back(k);
        data.pose_to_leaf.push_back({k, leaf_index, 0});
      }
      nodes.push_back(node);
    }
  }
  data.level_begin.push_back(static_cast<std::uint32_t>(nodes.size()));
  std::sort(data.pose_to_leaf.begin(), data.pose_to_leaf.end(),
            [](const PoseLeaf& a, const PoseLeaf& b) { return a.key < b.key; });

  for (int l = 0; l < 4; ++l)
    rep.nodes_per_level[l] = static_cast<std::int64_t>(data.level_begin[l + 1] - data.level_begin[l]);
  rep.poses = static_cast<std::int64_t>(data.leaf_pose_keys.size());
  rep.mean_poses_per_leaf =
      rep.nodes_per_level[3] > 0 ? static_cast<double>(rep.poses) / rep.nodes_per_level[3] : 0;
  rep.seconds_total = SecondsSince(t_start);
  if (!data.IsValid(&why)) throw std::logic_error("tree build produced an invalid tree: " + why);
  if (report) *report = rep;
  return data;
}

}  // namespace mvpose::exemplar
