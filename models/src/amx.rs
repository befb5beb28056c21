//! Matmuls in bf16 on Intel AMX (Sapphire Rapids and later): the fused update's
//! `td3.update = "fused_bf16"`.
//!
//! Why by hand: no crate on crates.io drives AMX, and Rust's AMX intrinsics are nightly-only
//! (rust-lang/rust#126622), so the few instructions needed (`ldtilecfg`, `tileloadd`,
//! `tdpbf16ps`, `tilestored`) are inline assembly. The operands are rounded to bf16 (round to
//! nearest even) and packed, the products summed in f32 by the tile unit: ≈ 3 significant
//! digits per product, what bf16 training uses elsewhere. Where the CPU or the OS lacks AMX,
//! the same rounding is applied and the product taken by `gemm` in f32 — the same numbers up to
//! the order of f32 additions, so a run with `fused_bf16` behaves alike on any x86-64.

use std::cell::RefCell;
use std::sync::OnceLock;

/// Whether this process may use AMX bf16: the CPU reports AMX-TILE and AMX-BF16, and Linux grants
/// the tile data state (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`), asked once.
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        let max = std::arch::x86_64::__cpuid(0).eax;
        let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
        let (tile, bf16) = (leaf7.edx & (1 << 24) != 0, leaf7.edx & (1 << 22) != 0);
        if max < 7 || !tile || !bf16 {
            return false;
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with two integer arguments; it changes only this process's
        // permission to use the tile state.
        unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0 }
    })
}

/// `x` rounded to bf16 (nearest, ties to even), as the high half of an f32's bits.
#[inline(always)]
fn round(x: f32) -> u32 {
    let b = x.to_bits();
    b.wrapping_add(0x7fff + ((b >> 16) & 1)) & 0xffff_0000
}

/// Two values as one pair of bf16 (the tile unit's layout: `lo` in the low half).
#[inline(always)]
fn pair(lo: f32, hi: f32) -> u32 {
    round(hi) | (round(lo) >> 16)
}

#[inline(always)]
fn up(x: usize, to: usize) -> usize {
    x.div_ceil(to) * to
}

struct Scratch {
    a: Vec<u32>,
    b: Vec<u32>,
    c: Vec<f32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = const { RefCell::new(Scratch { a: Vec::new(), b: Vec::new(), c: Vec::new() }) };
}

/// `a` (m × k, or stored transposed k × m when `a_t`) as bf16 pairs along k: `[mp][kp / 2]`,
/// zero-padded. (Compiled for AVX-512, which every CPU with AMX has: it is only called where
/// [`available`].)
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
fn pack_a(out: &mut Vec<u32>, a: &[f32], m: usize, k: usize, a_t: bool, mp: usize, kp: usize) {
    let half = kp / 2;
    out.clear();
    out.resize(mp * half, 0);
    let at = |r: usize, j: usize| if a_t { a[j * m + r] } else { a[r * k + j] };
    if a_t {
        // Two stored rows (k, k + 1) at a time, read along m.
        for p in 0..k / 2 {
            let (r0, r1) = (&a[2 * p * m..2 * p * m + m], &a[(2 * p + 1) * m..(2 * p + 1) * m + m]);
            for r in 0..m {
                out[r * half + p] = pair(r0[r], r1[r]);
            }
        }
    } else {
        for r in 0..m {
            let row = &a[r * k..r * k + k];
            let o = &mut out[r * half..r * half + k / 2];
            for (o, v) in o.iter_mut().zip(row.chunks_exact(2)) {
                *o = pair(v[0], v[1]);
            }
        }
    }
    if k % 2 == 1 {
        for r in 0..m {
            out[r * half + k / 2] = pair(at(r, k - 1), 0.0);
        }
    }
}

/// `b` (k × n, or stored transposed n × k when `b_t`) as bf16 pairs of consecutive k for each
/// column: `[kp / 2][np]`, zero-padded (the tile unit's "VNNI" layout). AVX-512 as [`pack_a`].
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
fn pack_b(out: &mut Vec<u32>, b: &[f32], k: usize, n: usize, b_t: bool, kp: usize, np: usize) {
    out.clear();
    out.resize(kp / 2 * np, 0);
    let at = |i: usize, j: usize| if b_t { b[j * k + i] } else { b[i * n + j] };
    if b_t {
        for j in 0..n {
            let col = &b[j * k..j * k + k];
            for (p, v) in col.chunks_exact(2).enumerate() {
                out[p * np + j] = pair(v[0], v[1]);
            }
        }
    } else {
        for p in 0..k / 2 {
            let (r0, r1) = (&b[2 * p * n..2 * p * n + n], &b[(2 * p + 1) * n..(2 * p + 1) * n + n]);
            for ((o, x), y) in out[p * np..p * np + n].iter_mut().zip(r0).zip(r1) {
                *o = pair(*x, *y);
            }
        }
    }
    if k % 2 == 1 {
        for j in 0..n {
            out[k / 2 * np + j] = pair(at(k - 1, j), 0.0);
        }
    }
}

/// The tile configuration: tiles 0–3 accumulate a 32 × 32 block of C (16 × 16 f32 each),
/// 4–5 hold A (16 rows × 32 bf16), 6–7 hold B (16 pairs of k × 16 columns).
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

const CONFIG: TileConfig = {
    let mut c = [0u8; 64];
    c[0] = 1; // palette 1
    let mut t = 0;
    while t < 8 {
        c[16 + 2 * t] = 64; // bytes per row
        c[48 + t] = 16; // rows
        t += 1;
    }
    TileConfig(c)
};

/// `c[mp × np] (+)= a · b` on the tile unit, from packed operands; `mp`, `np` multiples of 32,
/// `kp` of 32; `c` row stride `ldc` floats.
///
/// # Safety
/// [`available`] must be true; the buffers must hold the shapes above.
#[allow(clippy::too_many_arguments)]
unsafe fn kernel(mp: usize, np: usize, kp: usize, a: &[u32], b: &[u32], c: *mut f32, ldc: usize, accumulate: bool) {
    debug_assert!(a.len() >= mp * kp / 2 && b.len() >= kp / 2 * np);
    let (sa, sb, sc) = (kp * 2, np * 4, ldc * 4);
    // SAFETY (for every block below): pointers stay inside `a`, `b` (sized above) and `c`
    // (the caller's mp × ldc); the tile registers are used by nothing else in this process.
    unsafe {
        std::arch::asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly));
        for m0 in (0..mp).step_by(32) {
            for n0 in (0..np).step_by(32) {
                let c00 = c.add(m0 * ldc + n0);
                let (c01, c10, c11) = (c00.add(16), c00.add(16 * ldc), c00.add(16 * ldc + 16));
                if accumulate {
                    std::arch::asm!(
                        "tileloadd tmm0, [{c00} + {sc}*1]",
                        "tileloadd tmm1, [{c01} + {sc}*1]",
                        "tileloadd tmm2, [{c10} + {sc}*1]",
                        "tileloadd tmm3, [{c11} + {sc}*1]",
                        c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11, sc = in(reg) sc,
                        options(nostack, readonly),
                    );
                } else {
                    std::arch::asm!("tilezero tmm0", "tilezero tmm1", "tilezero tmm2", "tilezero tmm3", options(nostack, nomem));
                }
                for k0 in (0..kp).step_by(32) {
                    let pa0 = a.as_ptr().add(m0 * kp / 2 + k0 / 2);
                    let pa1 = pa0.add(16 * kp / 2);
                    let pb0 = b.as_ptr().add(k0 / 2 * np + n0);
                    let pb1 = pb0.add(16);
                    std::arch::asm!(
                        "tileloadd tmm4, [{pa0} + {sa}*1]",
                        "tileloadd tmm6, [{pb0} + {sb}*1]",
                        "tileloadd tmm5, [{pa1} + {sa}*1]",
                        "tileloadd tmm7, [{pb1} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        pa0 = in(reg) pa0, pa1 = in(reg) pa1, pb0 = in(reg) pb0, pb1 = in(reg) pb1, sa = in(reg) sa, sb = in(reg) sb,
                        options(nostack, readonly),
                    );
                }
                std::arch::asm!(
                    "tilestored [{c00} + {sc}*1], tmm0",
                    "tilestored [{c01} + {sc}*1], tmm1",
                    "tilestored [{c10} + {sc}*1], tmm2",
                    "tilestored [{c11} + {sc}*1], tmm3",
                    c00 = in(reg) c00, c01 = in(reg) c01, c10 = in(reg) c10, c11 = in(reg) c11, sc = in(reg) sc,
                    options(nostack),
                );
            }
        }
        std::arch::asm!("tilerelease", options(nostack, nomem));
    }
}

/// A B operand packed once for several products (a layer's weight, or its transpose).
#[derive(Clone, PartialEq)]
pub(crate) struct PackedB {
    data: Vec<u32>,
    k: usize,
    n: usize,
    kp: usize,
    np: usize,
}

impl std::fmt::Debug for PackedB {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "PackedB({} × {})", self.k, self.n)
    }
}

/// `b` (k × n, or stored transposed when `b_t`) packed for [`mm_packed`]; `None` where AMX is
/// not available (the products then go through [`mm`]).
pub(crate) fn pack(b: &[f32], k: usize, n: usize, b_t: bool) -> Option<PackedB> {
    available().then(|| {
        let (kp, np) = (up(k, 32), up(n, 32));
        let mut data = Vec::new();
        // SAFETY: AMX is available, so AVX-512 is.
        unsafe { pack_b(&mut data, b, k, n, b_t, kp, np) };
        PackedB { data, k, n, kp, np }
    })
}

/// `c[m×n] (+)= a[m×k] · b` for a `b` packed by [`pack`].
pub(crate) fn mm_packed(m: usize, c: &mut [f32], accumulate: bool, a: &[f32], a_t: bool, b: &PackedB) {
    let (n, k) = (b.n, b.k);
    assert!(c.len() >= m * n && a.len() >= m * k);
    SCRATCH.with_borrow_mut(|s| {
        let mut a_packed = std::mem::take(&mut s.a);
        // SAFETY: `b` was packed, so AMX and with it AVX-512 are available.
        unsafe { pack_a(&mut a_packed, a, m, k, a_t, up(m, 32), b.kp) };
        product(s, m, c, accumulate, &a_packed, &b.data, k, n, b.kp, b.np);
        s.a = a_packed;
    })
}

/// The tile product of packed operands into `c` (through the padded scratch where the shape
/// is not a whole number of 32 × 32 blocks).
#[allow(clippy::too_many_arguments)]
fn product(s: &mut Scratch, m: usize, c: &mut [f32], accumulate: bool, a: &[u32], b: &[u32], k: usize, n: usize, kp: usize, np: usize) {
    let mp = up(m, 32);
    debug_assert!(k <= kp && a.len() >= mp * kp / 2);
    if mp == m && np == n {
        // SAFETY: AMX is available (the operands were packed for it); c holds m × n floats.
        unsafe { kernel(mp, np, kp, a, b, c.as_mut_ptr(), n, accumulate) };
        return;
    }
    s.c.clear();
    s.c.resize(mp * np, 0.0);
    // SAFETY: as above, into the padded scratch.
    unsafe { kernel(mp, np, kp, a, b, s.c.as_mut_ptr(), np, false) };
    for r in 0..m {
        let (dst, src) = (&mut c[r * n..r * n + n], &s.c[r * np..r * np + n]);
        if accumulate {
            dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
        } else {
            dst.copy_from_slice(src);
        }
    }
}

/// `c[m×n] (+)= a[m×k] · b[k×n]` with both operands rounded to bf16 (`a_t` / `b_t`: the stored
/// matrix is the transpose), on AMX where [`available`], else the same rounding through `gemm`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn mm(m: usize, n: usize, k: usize, c: &mut [f32], accumulate: bool, a: &[f32], a_t: bool, b: &[f32], b_t: bool) {
    mm_on(available(), m, n, k, c, accumulate, a, a_t, b, b_t)
}

#[allow(clippy::too_many_arguments)]
fn mm_on(amx: bool, m: usize, n: usize, k: usize, c: &mut [f32], accumulate: bool, a: &[f32], a_t: bool, b: &[f32], b_t: bool) {
    assert!(c.len() >= m * n && a.len() >= m * k && b.len() >= k * n);
    assert!(!amx || available(), "AMX asked for where it is not available");
    if !amx {
        // The same operands, rounded, multiplied in f32.
        let rounded = |x: &[f32]| x.iter().map(|&v| f32::from_bits(round(v))).collect::<Vec<f32>>();
        return crate::fused::mm_f32(m, n, k, c, accumulate, &rounded(&a[..m * k]), a_t, &rounded(&b[..k * n]), b_t);
    }
    SCRATCH.with_borrow_mut(|s| {
        let (mp, np, kp) = (up(m, 32), up(n, 32), up(k, 32));
        let (mut pa, mut pb) = (std::mem::take(&mut s.a), std::mem::take(&mut s.b));
        // SAFETY: AMX is available (asserted above), so AVX-512 is.
        unsafe {
            pack_a(&mut pa, a, m, k, a_t, mp, kp);
            pack_b(&mut pb, b, k, n, b_t, kp, np);
        }
        product(s, m, c, accumulate, &pa, &pb, k, n, kp, np);
        (s.a, s.b) = (pa, pb);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(n: usize, seed: &mut u64) -> Vec<f32> {
        (0..n)
            .map(|_| {
                *seed ^= *seed << 13;
                *seed ^= *seed >> 7;
                *seed ^= *seed << 17;
                ((*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
            })
            .collect()
    }

    /// The product of the bf16-rounded operands, in f64.
    fn reference(m: usize, n: usize, k: usize, a: &[f32], a_t: bool, b: &[f32], b_t: bool) -> Vec<f64> {
        let r = |x: f32| f64::from(f32::from_bits(round(x)));
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|l| r(if a_t { a[l * m + i] } else { a[i * k + l] }) * r(if b_t { b[j * k + l] } else { b[l * n + j] })).sum();
            }
        }
        c
    }

    #[test]
    fn bf16_rounding_is_to_nearest_even() {
        let bf = |x: f32| f32::from_bits(round(x));
        assert_eq!(bf(1.0), 1.0);
        assert_eq!(bf(1.0 + 1.0 / 256.0), 1.0, "a tie goes to the even neighbour");
        assert_eq!(bf(1.0 + 3.0 / 256.0), 1.0 + 4.0 / 256.0, "a tie goes to the even neighbour");
        assert_eq!(bf(1.0 + 1.5 / 256.0), 1.0 + 2.0 / 256.0);
        assert_eq!(bf(f32::INFINITY), f32::INFINITY);
        assert!(bf(f32::NAN).is_nan());
        assert_eq!(bf(-2.5), -2.5);
    }

    /// Every layout the fused update uses (plain, A transposed, B transposed), shapes that need
    /// padding in every dimension, with and without accumulation: equal to the product of the
    /// rounded operands up to f32 summation, through gemm and on AMX (where the CPU has it:
    /// this project's machines do; elsewhere the test says so and checks the fallback only).
    #[test]
    fn the_bf16_product_is_the_product_of_the_rounded_operands() {
        if !available() {
            eprintln!("this CPU or OS has no AMX bf16: only the fallback is checked");
        }
        for amx in [false, available()] {
            products_match(amx);
        }
    }

    fn products_match(amx: bool) {
        let mut seed = 0x2545_f491_4f6c_dd1d;
        for &(m, n, k) in &[(64, 64, 64), (128, 256, 88), (37, 45, 19), (256, 96, 128), (33, 32, 1)] {
            for (a_t, b_t) in [(false, false), (true, false), (false, true)] {
                for accumulate in [false, true] {
                    let (a, b) = (random(m * k, &mut seed), random(k * n, &mut seed));
                    let start = random(m * n, &mut seed);
                    let mut c = start.clone();
                    mm_on(amx, m, n, k, &mut c, accumulate, &a, a_t, &b, b_t);
                    if amx {
                        // The packed-once path gives the same bits.
                        let mut c2 = start.clone();
                        mm_packed(m, &mut c2, accumulate, &a, a_t, &pack(&b, k, n, b_t).expect("AMX"));
                        assert_eq!(c, c2, "{m}×{n}×{k}: packed once vs per product");
                    }
                    let want = reference(m, n, k, &a, a_t, &b, b_t);
                    for i in 0..m * n {
                        let want = want[i] + if accumulate { f64::from(start[i]) } else { 0.0 };
                        let err = (f64::from(c[i]) - want).abs();
                        assert!(err < 1e-5 * (k as f64).sqrt() + 1e-6, "{m}×{n}×{k} a_t {a_t} b_t {b_t} acc {accumulate}: c[{i}] = {} vs {want} (AMX: {amx})", c[i]);
                    }
                }
            }
        }
    }
}
