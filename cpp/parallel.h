// Worker threads for the core's parallel loops: each caller's worker takes items from an
// atomic counter of its own until none are left, so the result does not depend on `threads`.
#pragma once
#include <algorithm>
#include <thread>
#include <vector>

namespace vtex {

// Runs worker() on min(threads, items) threads (at least one, the caller's own when one).
template <class F> void run_workers(int threads, long long items, F &&worker) {
    threads = int(std::max(1LL, std::min<long long>(threads, items)));
    if (threads == 1) {
        worker();
        return;
    }
    std::vector<std::thread> pool;
    for (int i = 0; i < threads; ++i) pool.emplace_back(worker);
    for (auto &t : pool) t.join();
}

}  // namespace vtex
