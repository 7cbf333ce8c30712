#pragma once
// Disjoint sets with path halving and union by size, on flat arrays.

#include <cstdint>
#include <numeric>
#include <utility>
#include <vector>

namespace moldcell::planner {

class UnionFind {
 public:
  explicit UnionFind(std::size_t n) : parent_(n), size_(n, 1) {
    std::iota(parent_.begin(), parent_.end(), 0u);
  }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  bool unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    if (size_[a] < size_[b]) std::swap(a, b);
    parent_[b] = a;
    size_[a] += size_[b];
    return true;
  }
  /// Dense 0-based labels of the sets, in order of first appearance; returns the set count.
  int labels(std::vector<std::int32_t>& label) {
    label.assign(parent_.size(), -1);
    std::vector<std::int32_t> root_label(parent_.size(), -1);
    int count = 0;
    for (std::uint32_t i = 0; i < parent_.size(); ++i) {
      const auto r = find(i);
      if (root_label[r] < 0) root_label[r] = count++;
      label[i] = root_label[r];
    }
    return count;
  }

 private:
  std::vector<std::uint32_t> parent_;
  std::vector<std::uint32_t> size_;
};

}  // namespace moldcell::planner
