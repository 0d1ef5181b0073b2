//! GEMM throughput at the PQM step's shapes on 1 and 2 threads: one
//! single-threaded gemm call, the rows split over two scoped threads, over a
//! two-thread rayon pool, and gemm's own parallel split. Answers whether the
//! second core can speed up the step's GEMMs at all (docs/BENCHMARKS.md).
//!
//! `cargo run --release --example gemm_threads -p pqm_core [-- ROUNDS]`

use std::time::Instant;

fn gemm_block(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    lhs: &[f32],
    rhs: &[f32],
    par: gemm::Parallelism,
) {
    // SAFETY: dst is m x n, lhs m x k, rhs k x n, all row-major and contiguous.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            1,
            k as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            par,
        );
    }
}

fn time(label: &str, flop: f64, reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    let s = t.elapsed().as_secs_f64() / reps as f64;
    let g = flop / s / 1e9;
    println!("{label:<28} {:>8.1} us  {g:>6.1} GFLOP/s", s * 1e6);
    g
}

fn main() {
    // The barrier pool takes its size from here: the caller plus one worker.
    std::env::set_var("RAYON_NUM_THREADS", "2");
    let rounds: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("pool");
    for _ in 0..rounds {
        for &(m, n, k) in &[
            (512, 512, 512),
            (256, 512, 512),
            (512, 512, 54),
            (512, 54, 512),
            (256, 256, 256),
        ] {
            let lhs: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
            let rhs: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
            let mut dst = vec![0f32; m * n];
            let flop = 2.0 * (m * n * k) as f64;
            let reps = (2e9 / flop) as usize + 1;
            println!("m={m} n={n} k={k}");
            let one = time("1 thread", flop, reps, || {
                gemm_block(m, n, k, &mut dst, &lhs, &rhs, gemm::Parallelism::None)
            });
            let half = m / 2;
            let scoped = time("2 scoped threads (rows)", flop, reps, || {
                let (a, b) = dst.split_at_mut(half * n);
                let (la, lb) = lhs.split_at(half * k);
                std::thread::scope(|s| {
                    s.spawn(|| gemm_block(half, n, k, a, la, &rhs, gemm::Parallelism::None));
                    gemm_block(m - half, n, k, b, lb, &rhs, gemm::Parallelism::None);
                });
            });
            let pooled = time("2-thread rayon pool (rows)", flop, reps, || {
                let (a, b) = dst.split_at_mut(half * n);
                let (la, lb) = lhs.split_at(half * k);
                pool.join(
                    || gemm_block(half, n, k, a, la, &rhs, gemm::Parallelism::None),
                    || gemm_block(m - half, n, k, b, lb, &rhs, gemm::Parallelism::None),
                );
            });
            let inside = pool.install(|| {
                time("rayon join, caller in pool", flop, reps, || {
                    let (a, b) = dst.split_at_mut(half * n);
                    let (la, lb) = lhs.split_at(half * k);
                    rayon::join(
                        || gemm_block(half, n, k, a, la, &rhs, gemm::Parallelism::None),
                        || gemm_block(m - half, n, k, b, lb, &rhs, gemm::Parallelism::None),
                    );
                })
            });
            let bp = candle_core::utils::barrier_pool();
            let barrier = time("candle barrier pool (rows)", flop, reps, || {
                let ptr = dst.as_mut_ptr() as usize;
                bp.execute(|tid| {
                    let (r0, r) = if tid == 0 {
                        (0, half)
                    } else {
                        (half, m - half)
                    };
                    // SAFETY: the two blocks write disjoint rows of dst.
                    let d = unsafe {
                        std::slice::from_raw_parts_mut((ptr as *mut f32).add(r0 * n), r * n)
                    };
                    gemm_block(
                        r,
                        n,
                        k,
                        d,
                        &lhs[r0 * k..(r0 + r) * k],
                        &rhs,
                        gemm::Parallelism::None,
                    );
                })
            });
            let own = time("gemm Rayon(2)", flop, reps, || {
                pool.install(|| {
                    gemm_block(m, n, k, &mut dst, &lhs, &rhs, gemm::Parallelism::Rayon(2))
                })
            });
            println!(
                "  speed-up over 1 thread: scoped {:.2}x, rayon {:.2}x, rayon inside {:.2}x, barrier pool {:.2}x, gemm {:.2}x",
                scoped / one,
                pooled / one,
                inside / one,
                barrier / one,
                own / one
            );
        }
    }
}
