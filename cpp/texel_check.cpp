#include "texel_check.h"

#include <cmath>
#include <vector>

namespace vtex {

namespace {

bool finite(float x) { return std::isfinite(x); }

bool bad_normal(const float *n) {
    // numpy: the length in double of the float32 components
    double x = n[0], y = n[1], z = n[2];
    double length = std::sqrt(x * x + y * y + z * z);
    return !std::isfinite(length) || (length > 1e-6 && std::fabs(length - 1.0) > 1e-3);
}

bool bad_sggx(const float *s) {
    for (int i = 0; i < 6; ++i)
        if (!finite(s[i])) return true;
    const float xx = s[0], yy = s[1], zz = s[2], xy = s[3], xz = s[4], yz = s[5];
    const double eps = -1e-5;
    if (xx < eps || yy < eps || zz < eps) return true;
    // the principal minors, in float32 and in the order of vtex.sggx.is_psd
    const float m_xy = xx * yy - xy * xy, m_xz = xx * zz - xz * xz, m_yz = yy * zz - yz * yz;
    if (m_xy < eps || m_xz < eps || m_yz < eps) return true;
    const float det = xx * (yy * zz - yz * yz) - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz);
    if (det < eps) return true;
    const float trace = (xx + yy) + zz;
    return !(std::fabs(trace - 1.0f) <= 1e-3);
}

}  // namespace

TexelRule texel_check(const TexelArrays &a) {
    const size_t m = a.m;
    for (size_t i = 0; i < m; ++i)
        if (!finite(a.density[i]) || a.density[i] < 0.0f || a.density[i] > 1.0f) return TexelRule::kDensity;
    for (size_t i = 0; i < m; ++i)
        if (bad_normal(a.normal + 3 * i)) return TexelRule::kNormal;
    for (size_t i = 0; i < 3 * m; ++i)
        if (!finite(a.albedo[i]) || a.albedo[i] < 0.0f) return TexelRule::kAlbedo;
    for (size_t i = 0; i < m; ++i)
        if (bad_sggx(a.sggx + 6 * i)) return TexelRule::kSggx;
    size_t inner = 0;
    for (size_t i = 0; i < m; ++i) {
        const int64_t c = a.child[i];
        if (c < -1) return TexelRule::kChildRange;
        if (c == -1) continue;
        if (c <= int64_t(i) || c + 8 > int64_t(m)) return TexelRule::kChildRange;
        ++inner;
    }
    if (8 * inner != m - 1) return TexelRule::kChildOnce;
    std::vector<uint8_t> parents(m, 0);
    for (size_t i = 0; i < m; ++i) {
        if (a.child[i] == -1) continue;
        for (int k = 0; k < 8; ++k) {
            uint8_t &p = parents[size_t(a.child[i]) + k];
            if (p < 2) ++p;
        }
    }
    for (size_t i = 1; i < m; ++i)
        if (parents[i] != 1) return TexelRule::kChildOnce;
    if (a.level_of[0] != 0) return TexelRule::kLevels;
    for (size_t i = 0; i < m; ++i) {
        if (a.level_of[i] > a.levels) return TexelRule::kLevels;
        if (a.child[i] == -1) continue;
        for (int k = 0; k < 8; ++k)
            if (a.level_of[size_t(a.child[i]) + k] != a.level_of[i] + 1) return TexelRule::kLevels;
    }
    return TexelRule::kNone;
}

}  // namespace vtex
