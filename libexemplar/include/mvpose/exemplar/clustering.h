// Partitional clustering with bounded group sizes (method/exemplar.md §5,
// after Gavrila 2007 §3.2), used to build the appearance levels of the
// exemplar tree, and the brute-force nearest-prototype assignment.
//
// Algorithm (the method gives the goal, not the procedure; this is ours):
//  1. Seeding like k-means++: the first prototype is drawn uniformly, every
//     further one with probability proportional to the squared distance to
//     the nearest prototype chosen so far (random numbers from a
//     std::mt19937 seeded with `seed`, so the result is reproducible).
//  2. Alternate for at most `iterations` rounds, stopping early when the set
//     of prototypes no longer changes:
//     a. assign every item to its nearest prototype (ties: lower item index);
//     b. enforce the size bounds: a group with fewer than `min_group_size`
//        members is merged whole into the group whose prototype is nearest to
//        its own; a group with more than `max_group_size` members is split in
//        two by 2-medoids (seeds: the member farthest from the medoid and the
//        member farthest from that one), the two halves rebalanced so that
//        each has at least `min_group_size` members, recursively until every
//        part fits. Merging and splitting change the number of groups, so
//        `target_groups` is the initial number only;
//     c. replace every prototype by the medoid of its group.
//  The returned groups are those of the last bound enforcement, with their
//  medoids, so the bounds always hold and every prototype is exactly the
//  medoid of its members: the member with the smallest mean distance to the
//  other members (ties: lower item index).
//
// Feasibility: the bounds must satisfy max_group_size >= 2 * min_group_size - 1
// (otherwise a group just above the maximum cannot be split into two valid
// halves) and n >= min_group_size.
//
// Determinism: distances are evaluated in parallel (TBB), but every sum and
// every choice is made in a fixed order, so the result depends only on the
// input and the seed, never on the number of threads. The distance function
// is called concurrently and must be thread-safe; it must be symmetric,
// finite and non-negative (a negative or NaN value throws).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mvpose::exemplar {

struct ClusteringOptions {
  // Initial number of groups; 0 = n / ((min_group_size + max_group_size) / 2),
  // at least 1 (with the default bounds: a single group).
  int target_groups = 0;
  int min_group_size = 1;
  int max_group_size = 1 << 30;
  int iterations = 20;  // alternation rounds, >= 1
  std::uint32_t seed = 1;

  // Sizes >= 1, max >= min, max >= 2 min - 1, iterations >= 1,
  // target_groups >= 0. *why names the offending field.
  bool IsValid(std::string* why = nullptr) const;
};

struct Clustering {
  // prototypes[g] is an item index; members[g] lists the items of group g in
  // increasing order and includes prototypes[g]. Groups are ordered by
  // prototype index; every item is in exactly one group.
  std::vector<int> prototypes;
  std::vector<std::vector<int>> members;

  int num_groups() const { return static_cast<int>(prototypes.size()); }
  // Group index of every item (n entries).
  std::vector<int> GroupOfItems(int n) const;
};

// Items 0..n-1 with a symmetric distance. Deterministic for a seed,
// independent of the thread count. Throws std::invalid_argument for invalid
// options, n < 0, or n < min_group_size (n = 0 gives an empty clustering).
Clustering ClusterPartitional(int n, const std::function<float(int, int)>& distance,
                              const ClusteringOptions& options);
// The same with a precomputed dense symmetric matrix (n*n floats, row-major).
Clustering ClusterPartitional(int n, const std::vector<float>& distance_matrix,
                              const ClusteringOptions& options);

// Dense distance matrix (n*n, row-major): each pair evaluated once
// (distance(i, j) with i < j), in parallel; symmetric with a zero diagonal.
std::vector<float> DistanceMatrix(int n, const std::function<float(int, int)>& distance);

// Nearest of `k` prototypes for the items [begin, end), by brute force and in
// parallel over items. *nearest and *nearest_distance are resized to
// end - begin; entry t belongs to item begin + t, so ranges computed
// separately (e.g. on other machines) concatenate to the result of the whole
// range. Ties go to the lower prototype index. nearest_distance may be null.
// Throws std::invalid_argument for end < begin, k < 1, a null `nearest`, or a
// NaN distance.
void AssignNearest(std::int64_t begin, std::int64_t end, int k,
                   const std::function<float(std::int64_t item, int prototype)>& distance,
                   std::vector<int>* nearest, std::vector<float>* nearest_distance);

}  // namespace mvpose::exemplar
