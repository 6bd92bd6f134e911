//! Numbers that JSON cannot hold: `serde_json` writes NaN and the
//! infinities as `null`. Read back, a scalar is NaN then, and a list leaves
//! them out (as the page always showed them).

use serde::{Deserialize, Deserializer};

/// A number, NaN where JSON has `null`.
pub(super) fn number<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
    Option::<f64>::deserialize(deserializer).map(|v| v.unwrap_or(f64::NAN))
}

/// A list of numbers, without those JSON has as `null`.
pub(super) fn numbers<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f64>, D::Error> {
    Vec::<Option<f64>>::deserialize(deserializer).map(|v| v.into_iter().flatten().collect())
}

/// Lists of numbers, without those JSON has as `null`.
pub(super) fn number_lists<'de, D: Deserializer<'de>>(
    deserializer: D,
) -> Result<Vec<Vec<f64>>, D::Error> {
    Vec::<Vec<Option<f64>>>::deserialize(deserializer).map(|v| {
        v.into_iter()
            .map(|l| l.into_iter().flatten().collect())
            .collect()
    })
}

/// Points without those of a coordinate JSON has as `null`.
pub(super) fn points<'de, D: Deserializer<'de>, const N: usize>(
    deserializer: D,
) -> Result<Vec<[f64; N]>, D::Error>
where
    [Option<f64>; N]: Deserialize<'de>,
{
    Vec::<[Option<f64>; N]>::deserialize(deserializer).map(complete_points)
}

/// Lists of points without those of a coordinate JSON has as `null`.
pub(super) fn point_lists<'de, D: Deserializer<'de>, const N: usize>(
    deserializer: D,
) -> Result<Vec<Vec<[f64; N]>>, D::Error>
where
    [Option<f64>; N]: Deserialize<'de>,
{
    Vec::<Vec<[Option<f64>; N]>>::deserialize(deserializer)
        .map(|lists| lists.into_iter().map(complete_points).collect())
}

fn complete_points<const N: usize>(points: Vec<[Option<f64>; N]>) -> Vec<[f64; N]> {
    points
        .into_iter()
        .filter(|p| p.iter().all(Option::is_some))
        .map(|p| p.map(|c| c.unwrap_or(f64::NAN)))
        .collect()
}
