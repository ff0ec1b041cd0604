//! SPEC's measurement noise (section 6), ported from `snnir/noise.py`: a counter-based
//! Gaussian keyed by (seed, episode, step). The integer part is exact; `ln`, `cos` and `sqrt`
//! are the platform's, as in numpy.

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;
const M1: u64 = 0xBF58_476D_1CE4_E5B9;
const M2: u64 = 0x94D0_49BB_1331_11EB;
const TWO_M53: f64 = 1.0 / 9_007_199_254_740_992.0; // 2^-53

/// splitmix64's finalizer of `x + golden` (SPEC's `mix`).
#[inline]
pub fn mix64(x: u64) -> u64 {
    let z = x.wrapping_add(GOLDEN);
    let z = (z ^ (z >> 30)).wrapping_mul(M1);
    let z = (z ^ (z >> 27)).wrapping_mul(M2);
    z ^ (z >> 31)
}

/// The standard normal value for (seed, episode, step k).
#[inline]
pub fn gaussian(seed: u64, episode: u64, k: u64) -> f64 {
    let base = mix64(mix64(seed).wrapping_add(episode));
    gaussian_from_base(base, k)
}

#[inline]
fn gaussian_from_base(base: u64, k: u64) -> f64 {
    let b1 = mix64(base.wrapping_add(k.wrapping_mul(2)));
    let b2 = mix64(base.wrapping_add(k.wrapping_mul(2)).wrapping_add(1));
    let u1 = ((b1 >> 11) as f64 + 1.0) * TWO_M53;
    let u2 = (b2 >> 11) as f64 * TWO_M53;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The seed of stream `s` of a run: `mix(mix(seed) ^ s)` (`snnir.noise.stream_seed`).
#[inline]
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    mix64(mix64(seed) ^ stream)
}

/// The uniform value in [0, 1) for (seed, episode, k) (`snnir.noise.uniform`; exact).
#[inline]
pub fn uniform(seed: u64, episode: u64, k: u64) -> f64 {
    let base = mix64(mix64(seed).wrapping_add(episode));
    (mix64(base.wrapping_add(k)) >> 11) as f64 * TWO_M53
}

/// The noise of one episode: `out[k] = std * gaussian(seed, episode, k)` (zeros if std == 0).
pub fn episode_noise(seed: u64, episode: u64, std: f64, out: &mut [f64]) {
    if std == 0.0 {
        out.fill(0.0);
        return;
    }
    let base = mix64(mix64(seed).wrapping_add(episode));
    for (k, o) in out.iter_mut().enumerate() {
        *o = std * gaussian_from_base(base, k as u64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_of_zero_is_splitmix_first_output() {
        assert_eq!(mix64(0), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn gaussian_moments() {
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|k| gaussian(7, 3, k)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.02,
            "{mean} {var}"
        );
    }

    #[test]
    fn episode_noise_equals_pointwise() {
        let mut out = [0.0; 5];
        episode_noise(11, 2, 0.5, &mut out);
        for (k, o) in out.iter().enumerate() {
            assert_eq!(*o, 0.5 * gaussian(11, 2, k as u64));
        }
    }
}
