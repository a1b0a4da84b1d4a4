// The per-thread block cache behind Taylor models' storage (sdcp/pool.hpp).
#include <doctest/doctest.h>

#include <cstring>
#include <thread>
#include <vector>

#include "sdcp/pool.hpp"
#include "sdcp/taylor_model.hpp"

using namespace sdcp;

TEST_CASE("pool: a freed block serves the next request of its size class, whole") {
  std::thread([] {  // a fresh thread: an empty cache
    CHECK(pool::cached_blocks() == 0);
    void* p = pool::take(700);  // class 1 KiB
    std::memset(p, 1, 1024);    // the whole class is the caller's (another request of it may reuse the block)
    pool::give(p, 700);
    CHECK(pool::cached_blocks() == 1);
    CHECK(pool::cached_bytes() == 1024);
    void* q = pool::take(1024);  // same class: the same block
    CHECK(q == p);
    CHECK(pool::cached_blocks() == 0);
    void* r = pool::take(1025);  // next class: a new block
    CHECK(r != p);
    std::memset(r, 2, 2048);
    pool::give(q, 1024);
    pool::give(r, 1025);
    CHECK(pool::cached_bytes() == 1024 + 2048);
    void* big = pool::take(std::size_t{1} << 17);  // beyond the largest class: never cached
    pool::give(big, std::size_t{1} << 17);
    CHECK(pool::cached_bytes() == 1024 + 2048);
    pool::give(nullptr, 64);
    CHECK(pool::cached_blocks() == 2);
  }).join();
}

TEST_CASE("pool: a thread keeps at most kCacheBytes") {
  std::thread([] {
    std::vector<void*> blocks;
    for (int i = 0; i < 40; ++i) blocks.push_back(pool::take(std::size_t{1} << 16));  // 40 x 64 KiB
    for (void* p : blocks) pool::give(p, std::size_t{1} << 16);
    CHECK(pool::cached_bytes() <= pool::kCacheBytes);
    CHECK(pool::cached_blocks() == pool::kCacheBytes >> 16);
  }).join();
}

TEST_CASE("pool: models made on one thread are freed on another") {
  // The engine's threads hand their results to the caller; a block freed on a thread that did not
  // take it joins that thread's cache and must serve any request of its class there.
  std::vector<TaylorModel> made(64);
  std::thread([&] {
    for (std::size_t k = 0; k < made.size(); ++k) {
      Coefficients lin(1 + k % 200, 0.5);
      made[k] = TaylorModel::affine(1.0, std::move(lin), Interval(0.0));
    }
  }).join();
  std::thread([&] {
    made.clear();  // every block goes into this thread's cache (or the heap past its cap)
    CHECK(pool::cached_blocks() > 0);
    for (std::size_t k = 0; k < 64; ++k) {
      Coefficients lin(1 + k % 200, -0.25);  // reuses them, each written in full
      const TaylorModel t = TaylorModel::affine(2.0, std::move(lin), Interval(0.0));
      CHECK(t.linear().back() == -0.25);
      CHECK(t.range().hi() == doctest::Approx(2.0 + 0.25 * static_cast<double>(1 + k % 200)));
    }
  }).join();
}
