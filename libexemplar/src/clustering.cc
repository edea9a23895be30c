// Partitional clustering with bounded group sizes; see clustering.h for the
// algorithm and its guarantees.
#include "mvpose/exemplar/clustering.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstddef>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace mvpose::exemplar {
namespace {

using DistanceFn = std::function<float(int, int)>;

struct Group {
  int prototype = -1;
  std::vector<int> members;  // increasing
};

float Checked(float v, std::int64_t i, std::int64_t j, const char* who) {
  if (!(v >= 0.f) || !std::isfinite(v)) {
    throw std::invalid_argument(std::string(who) + ": distance(" + std::to_string(i) + ", " +
                                std::to_string(j) + ") = " + std::to_string(v) +
                                "; expected a finite, non-negative value");
  }
  return v;
}

// The distance with d(i, i) = 0 without calling the function.
float Dist(const DistanceFn& distance, int i, int j) {
  if (i == j) return 0.f;
  return Checked(distance(i, j), i, j, "ClusterPartitional");
}

// Uniform in [0, 1) from 53 random bits; written out rather than using
// std::uniform_real_distribution, whose output is implementation-defined.
double Uniform01(std::mt19937& rng) {
  const std::uint64_t a = rng() >> 5;  // 27 bits
  const std::uint64_t b = rng() >> 6;  // 26 bits
  return (static_cast<double>(a) * 67108864.0 + static_cast<double>(b)) / 9007199254740992.0;
}

int UniformIndex(std::mt19937& rng, int n) {
  return std::min(n - 1, static_cast<int>(Uniform01(rng) * n));
}

// k-means++-style seeding (D^2 weighting).
std::vector<int> SeedPrototypes(int n, int k, const DistanceFn& distance, std::mt19937& rng) {
  std::vector<int> prototypes;
  prototypes.reserve(k);
  std::vector<char> chosen(n, 0);
  std::vector<double> weight(n, std::numeric_limits<double>::infinity());
  int last = UniformIndex(rng, n);
  while (true) {
    prototypes.push_back(last);
    chosen[last] = 1;
    weight[last] = 0;
    if (static_cast<int>(prototypes.size()) == k) break;
    tbb::parallel_for(tbb::blocked_range<int>(0, n), [&](const tbb::blocked_range<int>& r) {
      for (int i = r.begin(); i != r.end(); ++i) {
        if (chosen[i]) continue;
        const double d = Dist(distance, i, last);
        weight[i] = std::min(weight[i], d * d);
      }
    });
    double total = 0;
    for (int i = 0; i < n; ++i) total += weight[i];
    int next = -1;
    if (total > 0 && std::isfinite(total)) {
      const double target = Uniform01(rng) * total;
      double cumulative = 0;
      for (int i = 0; i < n; ++i) {
        if (weight[i] <= 0) continue;
        cumulative += weight[i];
        next = i;  // the last positive one if rounding leaves target unreached
        if (cumulative > target) break;
      }
    }
    if (next < 0) {  // every remaining item coincides with a prototype
      for (int i = 0; i < n; ++i) {
        if (!chosen[i]) {
          next = i;
          break;
        }
      }
    }
    last = next;
  }
  std::sort(prototypes.begin(), prototypes.end());
  return prototypes;
}

// Nearest-prototype groups; `prototypes` is sorted, so ties go to the lower
// prototype index. A prototype always stays in its own group.
std::vector<Group> AssignToPrototypes(int n, const std::vector<int>& prototypes,
                                      const DistanceFn& distance) {
  const int k = static_cast<int>(prototypes.size());
  std::vector<int> group_of_prototype(n, -1);
  for (int g = 0; g < k; ++g) group_of_prototype[prototypes[g]] = g;
  std::vector<int> assigned(n, -1);
  tbb::parallel_for(tbb::blocked_range<int>(0, n), [&](const tbb::blocked_range<int>& r) {
    for (int i = r.begin(); i != r.end(); ++i) {
      if (group_of_prototype[i] >= 0) {
        assigned[i] = group_of_prototype[i];
        continue;
      }
      float best = std::numeric_limits<float>::infinity();
      int best_g = 0;
      for (int g = 0; g < k; ++g) {
        const float d = Dist(distance, i, prototypes[g]);
        if (d < best) {
          best = d;
          best_g = g;
        }
      }
      assigned[i] = best_g;
    }
  });
  std::vector<Group> groups(k);
  for (int g = 0; g < k; ++g) groups[g].prototype = prototypes[g];
  for (int i = 0; i < n; ++i) groups[assigned[i]].members.push_back(i);
  return groups;
}

// Medoid of every group: parallel over (group, member) rows, each row summed
// serially in member order so the result does not depend on scheduling.
void UpdateMedoids(std::vector<Group>* groups, const DistanceFn& distance) {
  std::vector<std::pair<int, int>> rows;  // (group, position in members)
  for (int g = 0; g < static_cast<int>(groups->size()); ++g) {
    const int s = static_cast<int>((*groups)[g].members.size());
    if (s <= 2) continue;  // either member is a medoid; take the lower one
    for (int p = 0; p < s; ++p) rows.emplace_back(g, p);
  }
  std::vector<double> sums(rows.size(), 0.0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, rows.size()),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t t = r.begin(); t != r.end(); ++t) {
                        const auto& m = (*groups)[rows[t].first].members;
                        const int self = m[rows[t].second];
                        double sum = 0;
                        for (int j : m) sum += Dist(distance, self, j);
                        sums[t] = sum;
                      }
                    });
  for (auto& g : *groups) {
    assert(!g.members.empty());
    g.prototype = g.members.front();
  }
  std::vector<double> best(groups->size(), std::numeric_limits<double>::infinity());
  for (std::size_t t = 0; t < rows.size(); ++t) {
    const int g = rows[t].first;
    if (sums[t] < best[g]) {  // strict: ties keep the lower item index
      best[g] = sums[t];
      (*groups)[g].prototype = (*groups)[g].members[rows[t].second];
    }
  }
}

std::vector<int> MergeSorted(const std::vector<int>& a, const std::vector<int>& b) {
  std::vector<int> out(a.size() + b.size());
  std::merge(a.begin(), a.end(), b.begin(), b.end(), out.begin());
  return out;
}

// Farthest member from `from` (ties: lower index), computed in parallel.
int Farthest(const std::vector<int>& members, int from, const DistanceFn& distance) {
  std::vector<float> d(members.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, members.size()),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t t = r.begin(); t != r.end(); ++t)
                        d[t] = Dist(distance, members[t], from);
                    });
  std::size_t best = 0;
  for (std::size_t t = 1; t < d.size(); ++t)
    if (d[t] > d[best]) best = t;
  return members[best];
}

// Splits `group` (larger than max_size) by 2-medoids into parts of sizes in
// [min_size, max_size]; requires max_size >= 2 min_size - 1.
void SplitOversized(Group group, int min_size, int max_size, const DistanceFn& distance,
                    std::vector<Group>* out) {
  const int s = static_cast<int>(group.members.size());
  if (s <= max_size) {
    out->push_back(std::move(group));
    return;
  }
  assert(s >= 2 * min_size);
  const int center = group.prototype >= 0 ? group.prototype : group.members.front();
  const int a0 = Farthest(group.members, center, distance);
  int b0 = Farthest(group.members, a0, distance);
  if (b0 == a0) b0 = (group.members.front() == a0) ? group.members.back() : group.members.front();
  std::vector<Group> halves(2);
  halves[0].prototype = std::min(a0, b0);
  halves[1].prototype = std::max(a0, b0);
  std::vector<float> da(s), db(s);
  std::vector<char> side(s);
  constexpr int kTwoMedoidRounds = 5;
  for (int round = 0; round < kTwoMedoidRounds; ++round) {
    const int pa = halves[0].prototype, pb = halves[1].prototype;
    tbb::parallel_for(tbb::blocked_range<int>(0, s), [&](const tbb::blocked_range<int>& r) {
      for (int t = r.begin(); t != r.end(); ++t) {
        const int i = group.members[t];
        da[t] = Dist(distance, i, pa);
        db[t] = Dist(distance, i, pb);
        side[t] = (i == pa) ? 0 : (i == pb) ? 1 : (db[t] < da[t] ? 1 : 0);
      }
    });
    halves[0].members.clear();
    halves[1].members.clear();
    for (int t = 0; t < s; ++t) halves[side[t]].members.push_back(group.members[t]);
    if (round + 1 == kTwoMedoidRounds) break;
    UpdateMedoids(&halves, distance);
    if (halves[0].prototype == pa && halves[1].prototype == pb) break;
  }
  // Rebalance so both halves reach the minimum: move the members of the
  // larger half whose move costs least (d to the small prototype minus d to
  // their own), ties by item index.
  for (int small = 0; small < 2; ++small) {
    const int large = 1 - small;
    const int need = min_size - static_cast<int>(halves[small].members.size());
    if (need <= 0) continue;
    std::vector<std::pair<float, int>> candidates;  // (cost, position in group)
    for (int t = 0; t < s; ++t) {
      if (side[t] != large || group.members[t] == halves[large].prototype) continue;
      const float cost = small == 0 ? da[t] - db[t] : db[t] - da[t];
      candidates.emplace_back(cost, t);
    }
    std::sort(candidates.begin(), candidates.end());
    assert(static_cast<int>(candidates.size()) >= need);
    for (int c = 0; c < need; ++c) side[candidates[c].second] = static_cast<char>(small);
    halves[0].members.clear();
    halves[1].members.clear();
    for (int t = 0; t < s; ++t) halves[side[t]].members.push_back(group.members[t]);
  }
  for (auto& h : halves) SplitOversized(std::move(h), min_size, max_size, distance, out);
}

void EnforceBounds(std::vector<Group>* groups, int min_size, int max_size,
                   const DistanceFn& distance) {
  // Merges: the smallest undersized group (ties: lower prototype) goes whole
  // into the group with the nearest prototype.
  while (groups->size() > 1) {
    int g = -1;
    for (int h = 0; h < static_cast<int>(groups->size()); ++h) {
      const int size = static_cast<int>((*groups)[h].members.size());
      if (size >= min_size) continue;
      if (g < 0 || size < static_cast<int>((*groups)[g].members.size())) g = h;
    }
    if (g < 0) break;
    const int k = static_cast<int>(groups->size());
    std::vector<float> d(k, std::numeric_limits<float>::infinity());
    tbb::parallel_for(tbb::blocked_range<int>(0, k), [&](const tbb::blocked_range<int>& r) {
      for (int h = r.begin(); h != r.end(); ++h)
        if (h != g) d[h] = Dist(distance, (*groups)[g].prototype, (*groups)[h].prototype);
    });
    int target = g == 0 ? 1 : 0;
    for (int h = 0; h < k; ++h)
      if (h != g && d[h] < d[target]) target = h;
    (*groups)[target].members = MergeSorted((*groups)[target].members, (*groups)[g].members);
    groups->erase(groups->begin() + g);
  }
  // Splits.
  std::vector<Group> out;
  out.reserve(groups->size());
  for (auto& g : *groups) SplitOversized(std::move(g), min_size, max_size, distance, &out);
  *groups = std::move(out);
}

void SortByPrototype(std::vector<Group>* groups) {
  std::sort(groups->begin(), groups->end(),
            [](const Group& a, const Group& b) { return a.prototype < b.prototype; });
}

}  // namespace

bool ClusteringOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& msg) {
    if (why) *why = msg;
    return false;
  };
  if (target_groups < 0) return fail("target_groups must be >= 0 (0 = from the size bounds)");
  if (min_group_size < 1) return fail("min_group_size must be >= 1");
  if (max_group_size < min_group_size) return fail("max_group_size must be >= min_group_size");
  if (static_cast<std::int64_t>(max_group_size) < 2 * static_cast<std::int64_t>(min_group_size) - 1)
    return fail("max_group_size must be >= 2 * min_group_size - 1 (so that an oversized group "
                "can be split into two valid groups)");
  if (iterations < 1) return fail("iterations must be >= 1");
  return true;
}

std::vector<int> Clustering::GroupOfItems(int n) const {
  std::vector<int> out(std::max(n, 0), -1);
  for (int g = 0; g < num_groups(); ++g)
    for (int i : members[g])
      if (i >= 0 && i < n) out[i] = g;
  return out;
}

Clustering ClusterPartitional(int n, const std::function<float(int, int)>& distance,
                              const ClusteringOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("ClusterPartitional: options: " + why);
  if (n < 0) throw std::invalid_argument("ClusterPartitional: n = " + std::to_string(n) + " < 0");
  if (!distance) throw std::invalid_argument("ClusterPartitional: no distance function");
  Clustering result;
  if (n == 0) return result;
  if (n < options.min_group_size) {
    throw std::invalid_argument("ClusterPartitional: " + std::to_string(n) +
                                " items cannot form a group of min_group_size " +
                                std::to_string(options.min_group_size));
  }
  int k = options.target_groups;
  if (k == 0) {
    const double mean_size =
        0.5 * (static_cast<double>(options.min_group_size) + options.max_group_size);
    k = static_cast<int>(std::llround(n / mean_size));
  }
  k = std::clamp(k, 1, std::max(1, n / options.min_group_size));

  std::mt19937 rng(options.seed);
  std::vector<int> prototypes = SeedPrototypes(n, k, distance, rng);
  std::vector<Group> groups;
  for (int it = 0; it < options.iterations; ++it) {
    groups = AssignToPrototypes(n, prototypes, distance);
    EnforceBounds(&groups, options.min_group_size, options.max_group_size, distance);
    UpdateMedoids(&groups, distance);
    SortByPrototype(&groups);
    std::vector<int> next(groups.size());
    for (std::size_t g = 0; g < groups.size(); ++g) next[g] = groups[g].prototype;
    if (next == prototypes) break;
    prototypes = std::move(next);
  }
  result.prototypes.reserve(groups.size());
  result.members.reserve(groups.size());
  for (auto& g : groups) {
    result.prototypes.push_back(g.prototype);
    result.members.push_back(std::move(g.members));
  }
  return result;
}

Clustering ClusterPartitional(int n, const std::vector<float>& distance_matrix,
                              const ClusteringOptions& options) {
  if (n < 0) throw std::invalid_argument("ClusterPartitional: n = " + std::to_string(n) + " < 0");
  const std::size_t expected = static_cast<std::size_t>(n) * static_cast<std::size_t>(n);
  if (distance_matrix.size() != expected) {
    throw std::invalid_argument("ClusterPartitional: distance_matrix has " +
                                std::to_string(distance_matrix.size()) + " entries, expected n*n = " +
                                std::to_string(expected));
  }
  const float* m = distance_matrix.data();
  const std::size_t stride = static_cast<std::size_t>(n);
  return ClusterPartitional(
      n, [m, stride](int i, int j) { return m[static_cast<std::size_t>(i) * stride + j]; },
      options);
}

std::vector<float> DistanceMatrix(int n, const std::function<float(int, int)>& distance) {
  if (n < 0) throw std::invalid_argument("DistanceMatrix: n = " + std::to_string(n) + " < 0");
  if (!distance) throw std::invalid_argument("DistanceMatrix: no distance function");
  const std::size_t stride = static_cast<std::size_t>(n);
  std::vector<float> m(stride * stride, 0.f);
  tbb::parallel_for(tbb::blocked_range<int>(0, n, 1), [&](const tbb::blocked_range<int>& r) {
    for (int i = r.begin(); i != r.end(); ++i) {
      for (int j = i + 1; j < n; ++j) {
        const float v = Checked(distance(i, j), i, j, "DistanceMatrix");
        m[i * stride + j] = v;
        m[j * stride + i] = v;
      }
    }
  });
  return m;
}

void AssignNearest(std::int64_t begin, std::int64_t end, int k,
                   const std::function<float(std::int64_t item, int prototype)>& distance,
                   std::vector<int>* nearest, std::vector<float>* nearest_distance) {
  if (end < begin) {
    throw std::invalid_argument("AssignNearest: range [" + std::to_string(begin) + ", " +
                                std::to_string(end) + ") has end < begin");
  }
  if (k < 1) throw std::invalid_argument("AssignNearest: k = " + std::to_string(k) + ", expected >= 1");
  if (!nearest) throw std::invalid_argument("AssignNearest: null output `nearest`");
  if (!distance) throw std::invalid_argument("AssignNearest: no distance function");
  const std::size_t count = static_cast<std::size_t>(end - begin);
  nearest->assign(count, 0);
  if (nearest_distance) nearest_distance->assign(count, 0.f);
  tbb::parallel_for(tbb::blocked_range<std::int64_t>(begin, end),
                    [&](const tbb::blocked_range<std::int64_t>& r) {
                      for (std::int64_t i = r.begin(); i != r.end(); ++i) {
                        float best = std::numeric_limits<float>::infinity();
                        int best_p = -1;
                        for (int p = 0; p < k; ++p) {
                          const float d = distance(i, p);
                          if (std::isnan(d)) {
                            throw std::invalid_argument(
                                "AssignNearest: distance(" + std::to_string(i) + ", " +
                                std::to_string(p) + ") is NaN");
                          }
                          if (best_p < 0 || d < best) {
                            best = d;
                            best_p = p;
                          }
                        }
                        (*nearest)[static_cast<std::size_t>(i - begin)] = best_p;
                        if (nearest_distance)
                          (*nearest_distance)[static_cast<std::size_t>(i - begin)] = best;
                      }
                    });
}

}  // namespace mvpose::exemplar
