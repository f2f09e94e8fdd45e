// OctoMap side of the Fly0 occupancy-map benchmark (bench/octomap/run.sh).
//
// Reads a scan file written by `cargo run --release -p fly0-edge --example
// write_scan` (layout documented in fly0_edge::occupancy::synthetic::ScanFile),
// and times OcTree::insertPointCloud (full ray casting, max range from the
// file, no lazy evaluation, no discretisation) over several runs:
//
//   full   : fresh OcTree(voxel) per run, unbounded rays (OctoMap's default)
//   steady : the same scan re-inserted into one tree (after one warm-up)
//   clipped: fresh tree per run, OctoMap's own update algorithm
//            (computeRayKeys into KeySets, occupied cells win, updateNode) on
//            exactly the segments the Rust map casts: each ray clipped to the
//            max range and to the Rust window, endpoints outside the window or
//            beyond the max range leave no occupied cell. The same work as the
//            Rust ring buffer, done the OctoMap way.
//
// (OctoMap's own useBBXLimit is not used: it drops every ray whose endpoint
// is outside the box instead of clipping it, i.e. it skips most of the work.)
//
// Prints per-case median / P95 / min in ms and a RESULT line for run.sh.
//
// Build: g++ -O2 -o octomap_insert octomap_insert.cpp -loctomap -loctomath

#include <octomap/octomap.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace {

struct ScanFile {
  double t[3];
  double q[4];  // x, y, z, w
  double win_min[3];
  double win_max[3];
  double max_range;
  double voxel;
  std::vector<float> xyz;  // lidar frame
};

bool read_scan(const char* path, ScanFile* out) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  std::vector<char> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  const size_t header = 136;
  if (b.size() < header || std::memcmp(b.data(), "FLY0SCN1", 8) != 0) return false;
  uint32_t n = 0;
  std::memcpy(&n, b.data() + 8, 4);
  if (b.size() != header + 12ull * n) return false;
  auto f64 = [&](size_t at) {
    double v;
    std::memcpy(&v, b.data() + at, 8);
    return v;
  };
  for (int i = 0; i < 3; ++i) out->t[i] = f64(16 + 8 * i);
  for (int i = 0; i < 4; ++i) out->q[i] = f64(40 + 8 * i);
  for (int i = 0; i < 3; ++i) out->win_min[i] = f64(72 + 8 * i);
  for (int i = 0; i < 3; ++i) out->win_max[i] = f64(96 + 8 * i);
  out->max_range = f64(120);
  out->voxel = f64(128);
  out->xyz.resize(3ull * n);
  std::memcpy(out->xyz.data(), b.data() + header, 12ull * n);
  return true;
}

struct Stats {
  double median, p95, min;
};

Stats stats(std::vector<double> ms) {
  std::sort(ms.begin(), ms.end());
  auto at = [&](double q) { return ms[static_cast<size_t>(q * (ms.size() - 1) + 0.5)]; };
  return {at(0.5), at(0.95), ms.front()};
}

double now_ms() {
  using clock = std::chrono::steady_clock;
  return std::chrono::duration<double, std::milli>(clock::now().time_since_epoch()).count();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s SCAN.bin [RUNS]\n", argv[0]);
    return 2;
  }
  const int runs = argc > 2 ? std::max(1, std::atoi(argv[2])) : 10;
  ScanFile s;
  if (!read_scan(argv[1], &s)) {
    std::fprintf(stderr, "%s: cannot read scan file %s\n", argv[0], argv[1]);
    return 1;
  }
  // Points closer than the Rust map's min range (0.1 m: the sensor's blind
  // zone and the driver's all-zero "no return" points) are dropped, as the
  // Rust map drops them; OctoMap would insert them as hits at the sensor.
  const double min_range = 0.1;
  octomap::Pointcloud cloud;
  cloud.reserve(s.xyz.size() / 3);
  for (size_t i = 0; i + 2 < s.xyz.size(); i += 3) {
    const octomap::point3d p(s.xyz[i], s.xyz[i + 1], s.xyz[i + 2]);
    if (p.norm() >= min_range) cloud.push_back(p);
  }
  // world_from_lidar; octomath::Quaternion takes (w, x, y, z).
  const octomap::pose6d frame(octomath::Vector3(s.t[0], s.t[1], s.t[2]),
                              octomath::Quaternion(s.q[3], s.q[0], s.q[1], s.q[2]));
  const octomap::point3d sensor_in_frame(0, 0, 0);

  auto insert = [&](octomap::OcTree& tree) {
    const double t0 = now_ms();
    tree.insertPointCloud(cloud, sensor_in_frame, frame, s.max_range, false, false);
    return now_ms() - t0;
  };

  // The "clipped" case: Liang-Barsky clip of origin->end to the window box.
  const octomap::point3d origin = frame.trans();
  auto clip = [&](const octomap::point3d& a, const octomap::point3d& b, octomap::point3d* ca,
                  octomap::point3d* cb) {
    double t0 = 0.0, t1 = 1.0;
    for (int i = 0; i < 3; ++i) {
      const double d = b(i) - a(i);
      if (d == 0.0) {
        if (a(i) < s.win_min[i] || a(i) > s.win_max[i]) return false;
        continue;
      }
      double ta = (s.win_min[i] - a(i)) / d, tb = (s.win_max[i] - a(i)) / d;
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
      if (t0 > t1) return false;
    }
    *ca = a + (b - a) * static_cast<float>(t0);
    *cb = a + (b - a) * static_cast<float>(t1);
    return true;
  };
  auto inside = [&](const octomap::point3d& p) {
    for (int i = 0; i < 3; ++i)
      if (p(i) < s.win_min[i] || p(i) >= s.win_max[i]) return false;
    return true;
  };
  auto insert_clipped = [&](octomap::OcTree& tree) {
    const double t0 = now_ms();
    octomap::KeySet free_cells, occupied_cells;
    octomap::KeyRay ray;
    for (size_t i = 0; i < cloud.size(); ++i) {
      const octomap::point3d p = frame.transform(cloud[i]);
      const double range = (p - origin).norm();
      const bool in_range = range <= s.max_range;
      const octomap::point3d end = in_range ? p : origin + (p - origin) * static_cast<float>(s.max_range / range);
      const bool hit = in_range && inside(end);
      octomap::point3d a, b;
      if (!clip(origin, end, &a, &b)) continue;
      if (tree.computeRayKeys(a, hit ? end : b, ray)) free_cells.insert(ray.begin(), ray.end());
      octomap::OcTreeKey key;
      if (hit && tree.coordToKeyChecked(end, key)) occupied_cells.insert(key);
    }
    for (auto it = free_cells.begin(); it != free_cells.end();) {
      if (occupied_cells.count(*it)) it = free_cells.erase(it);
      else ++it;
    }
    for (const auto& k : free_cells) tree.updateNode(k, false, false);
    for (const auto& k : occupied_cells) tree.updateNode(k, true, false);
    return now_ms() - t0;
  };

  std::vector<double> full, steady, clipped;
  size_t leaves_full = 0, leaves_clipped = 0;
  for (int r = 0; r < runs; ++r) {
    octomap::OcTree tree(s.voxel);
    full.push_back(insert(tree));
    leaves_full = tree.getNumLeafNodes();
  }
  {
    octomap::OcTree tree(s.voxel);
    insert(tree);
    for (int r = 0; r < runs; ++r) steady.push_back(insert(tree));
  }
  for (int r = 0; r < runs; ++r) {
    octomap::OcTree tree(s.voxel);
    clipped.push_back(insert_clipped(tree));
    leaves_clipped = tree.getNumLeafNodes();
  }
  const Stats f = stats(full), st = stats(steady), c = stats(clipped);
  std::printf("scan: %s, %zu points, voxel %.3f m, max range %.1f m, %d runs per case\n", argv[1],
              cloud.size(), s.voxel, s.max_range, runs);
  std::printf("octomap    full: median %.3f ms  p95 %.3f ms  min %.3f ms  (%zu leaves)\n", f.median, f.p95,
              f.min, leaves_full);
  std::printf("octomap  steady: median %.3f ms  p95 %.3f ms  min %.3f ms\n", st.median, st.p95, st.min);
  std::printf("octomap clipped: median %.3f ms  p95 %.3f ms  min %.3f ms  (%zu leaves)\n", c.median, c.p95,
              c.min, leaves_clipped);
  std::printf("RESULT octomap_full_median_ms=%.4f octomap_full_p95_ms=%.4f octomap_steady_median_ms=%.4f "
              "octomap_clipped_median_ms=%.4f octomap_clipped_p95_ms=%.4f\n",
              f.median, f.p95, st.median, c.median, c.p95);
  return 0;
}
