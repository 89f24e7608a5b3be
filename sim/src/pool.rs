//! The one thread pool of the harness: independent jobs on up to `threads`
//! workers (rayon), results in the jobs' order, so the output of a sweep
//! does not depend on the number of threads.

use rayon::prelude::*;

/// `f` over `items` on up to `threads` threads (at least one), results in
/// the order of `items`. Falls back to the calling thread when a pool
/// cannot be built.
pub fn map<I: Sync, R: Send>(
    items: &[I],
    threads: usize,
    f: impl Fn(&I) -> R + Sync + Send,
) -> Vec<R> {
    let n = threads.clamp(1, items.len().max(1));
    match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
        Ok(pool) => pool.install(|| items.par_iter().map(&f).collect()),
        Err(_) => items.iter().map(f).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_the_items_order_whatever_the_threads() {
        let items: Vec<u64> = (0..97).collect();
        let one = map(&items, 1, |x| x * x + 1);
        for threads in [2, 3, 8, 200] {
            assert_eq!(map(&items, threads, |x| x * x + 1), one, "{threads}");
        }
        assert_eq!(one[96], 96 * 96 + 1);
        assert!(map(&[] as &[u64], 4, |x| *x).is_empty());
    }
}
