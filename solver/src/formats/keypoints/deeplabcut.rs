//! DeepLabCut's CSV: its header rows, then one row per frame.

use super::{KeypointLayout, Keypoints2d, KeypointsError, Place, Source, ValueProblem};

/// The most slots (individuals × bodyparts) a DeepLabCut row may have per
/// group of `x, y(, likelihood)` columns in its header: a file whose
/// individuals share their bodyparts has one slot per group, one with a
/// few unique bodyparts (maDLC's `single`) a few more.
pub const MAX_GRID_PER_COLUMN_GROUP: usize = 4;

/// The cells of one CSV line: commas separate them, a cell in double quotes
/// may hold commas and `""` for a quote.
fn csv_cells(line: &str) -> Option<Vec<String>> {
    let mut cells = Vec::new();
    let mut cell = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                cell.push('"');
            }
            (true, '"') => quoted = false,
            (false, '"') if cell.is_empty() => quoted = true,
            (false, ',') => cells.push(std::mem::take(&mut cell)),
            (_, c) => cell.push(c),
        }
    }
    if quoted {
        return None;
    }
    cells.push(cell);
    Some(cells)
}

/// One bodypart of one individual: its columns.
struct ColumnGroup {
    individual: usize,
    bodypart: usize,
    x: usize,
    y: usize,
    likelihood: Option<usize>,
}

/// A DeepLabCut header: the index columns, the individuals and bodyparts,
/// and each pair's columns.
struct DlcHeader {
    columns: usize,
    index_columns: usize,
    individuals: usize,
    bodyparts: Vec<String>,
    groups: Vec<ColumnGroup>,
}

/// The header's rows: a row's line and cells.
struct HeaderRows {
    individuals: Option<(usize, Vec<String>)>,
    bodyparts: (usize, Vec<String>),
    coords: (usize, Vec<String>),
    columns: usize,
}

/// Reads the `scorer`, (`individuals`,) `bodyparts` and `coords` rows, each
/// of the scorer row's cell count.
fn header_rows<'t>(
    source: &Source<'_>,
    lines: &mut impl Iterator<Item = (usize, &'t str)>,
) -> Result<HeaderRows, KeypointsError> {
    let mut last_line = 0;
    let mut next_row = |expected: &str| -> Result<(usize, Vec<String>), KeypointsError> {
        let (line, text) = lines.next().ok_or_else(|| {
            source.csv(
                last_line + 1,
                format!("the file ends before the {expected} row"),
            )
        })?;
        last_line = line;
        let cells =
            csv_cells(text).ok_or_else(|| source.csv(line, "a quote is not closed".into()))?;
        Ok((line, cells))
    };
    let named =
        |row: &(usize, Vec<String>), name: &str| row.1.first().map(|c| c.trim()) == Some(name);
    let scorer = next_row("scorer")?;
    if !named(&scorer, "scorer") {
        return Err(source.csv(
            scorer.0,
            "the first row is not DeepLabCut's scorer row".into(),
        ));
    }
    let mut bodyparts = next_row("bodyparts")?;
    let individuals = if named(&bodyparts, "individuals") {
        Some(std::mem::replace(&mut bodyparts, next_row("bodyparts")?))
    } else {
        None
    };
    if !named(&bodyparts, "bodyparts") {
        return Err(source.csv(bodyparts.0, "expected the bodyparts row".into()));
    }
    let coords = next_row("coords")?;
    if !named(&coords, "coords") {
        return Err(source.csv(coords.0, "expected the coords row".into()));
    }
    let columns = scorer.1.len();
    for (line, cells) in [&bodyparts, &coords]
        .into_iter()
        .chain(individuals.as_ref())
    {
        if cells.len() != columns {
            return Err(source.csv(
                *line,
                format!("{} cells where the scorer row has {columns}", cells.len()),
            ));
        }
    }
    Ok(HeaderRows {
        individuals,
        bodyparts,
        coords,
        columns,
    })
}

/// The header: its rows, then the columns grouped by individual and
/// bodypart.
fn dlc_header<'t>(
    source: &Source<'_>,
    lines: &mut impl Iterator<Item = (usize, &'t str)>,
) -> Result<DlcHeader, KeypointsError> {
    let HeaderRows {
        individuals: individuals_row,
        bodyparts: (line, bodyparts_row),
        coords: (coords_line, coords),
        columns,
    } = header_rows(source, lines)?;
    let index_columns = coords
        .iter()
        .position(|c| c.trim() == "x")
        .ok_or_else(|| source.csv(coords_line, "no x column".into()))?;
    if coords[1..index_columns]
        .iter()
        .any(|c| !c.trim().is_empty())
    {
        return Err(source.csv(coords_line, "a coordinate before the first x".into()));
    }
    let mut individual_names: Vec<&str> = Vec::new();
    let mut bodyparts: Vec<String> = Vec::new();
    let mut groups: Vec<ColumnGroup> = Vec::new();
    let mut column = index_columns;
    let owner = |j: usize| {
        (
            individuals_row.as_ref().map_or("", |(_, r)| r[j].trim()),
            bodyparts_row[j].trim(),
        )
    };
    while column < columns {
        let (individual, bodypart) = owner(column);
        let same = |j: usize, name: &str| {
            j < columns && owner(j) == (individual, bodypart) && coords[j].trim() == name
        };
        if coords[column].trim() != "x" || !same(column + 1, "y") {
            return Err(source.csv(
                coords_line,
                format!(
                    "column {}: expected x then y of a bodypart, found {:?}",
                    column + 1,
                    coords[column].trim()
                ),
            ));
        }
        if bodypart.is_empty() {
            return Err(source.csv(line, format!("column {}: no bodypart name", column + 1)));
        }
        let likelihood = same(column + 2, "likelihood").then_some(column + 2);
        let individual_index = individual_names
            .iter()
            .position(|&n| n == individual)
            .unwrap_or_else(|| {
                individual_names.push(individual);
                individual_names.len() - 1
            });
        let bodypart_index = bodyparts
            .iter()
            .position(|n| n == bodypart)
            .unwrap_or_else(|| {
                bodyparts.push(bodypart.to_owned());
                bodyparts.len() - 1
            });
        if groups
            .iter()
            .any(|g| g.individual == individual_index && g.bodypart == bodypart_index)
        {
            return Err(source.csv(
                line,
                format!(
                    "column {}: bodypart {bodypart:?} of {individual:?} given twice",
                    column + 1
                ),
            ));
        }
        groups.push(ColumnGroup {
            individual: individual_index,
            bodypart: bodypart_index,
            x: column,
            y: column + 1,
            likelihood,
        });
        column += if likelihood.is_some() { 3 } else { 2 };
    }
    if individual_names.len() * bodyparts.len() > MAX_GRID_PER_COLUMN_GROUP * groups.len() {
        return Err(source.csv(
            line,
            format!(
                "{} individuals × {} bodyparts make {} slots a row, more than {MAX_GRID_PER_COLUMN_GROUP} per bodypart of the header's {}",
                individual_names.len(),
                bodyparts.len(),
                individual_names.len() * bodyparts.len(),
                groups.len()
            ),
        ));
    }
    Ok(DlcHeader {
        columns,
        index_columns,
        individuals: individual_names.len(),
        bodyparts,
        groups,
    })
}

/// Reads a DeepLabCut CSV (predictions, or labels without likelihood):
/// one [`Keypoints2d`] per row, its layout the bodyparts
/// ([`KeypointLayout::Named`], in the header's order), one person per
/// individual (one for a single-animal file), its frame label the row's
/// index cells (joined by `/` where a labelled-data file has three).
/// Empty cells are keypoints not detected; without a likelihood column a
/// keypoint's confidence is 1.
///
/// # Errors
/// A header that is not DeepLabCut's, rows of another cell count than the
/// header, a cell that is not a finite number, an `x` without its `y`, a
/// likelihood missing or negative where `x` and `y` are given.
pub fn read_deeplabcut_csv(text: &str, file: &str) -> Result<Vec<Keypoints2d>, KeypointsError> {
    let source = Source { file };
    let mut lines = text
        .split('\n')
        .map(|line| line.strip_suffix('\r').unwrap_or(line))
        .enumerate()
        .map(|(k, line)| (k + 1, line))
        .filter(|(_, line)| !line.trim().is_empty());
    let header = dlc_header(&source, &mut lines)?;
    let layout = KeypointLayout::Named(header.bodyparts.clone());
    let mut frames = Vec::new();
    for (frame, (line, text)) in lines.enumerate() {
        let cells =
            csv_cells(text).ok_or_else(|| source.csv(line, "a quote is not closed".into()))?;
        if cells.len() != header.columns {
            return Err(source.csv(
                line,
                format!(
                    "{} cells where the header has {}",
                    cells.len(),
                    header.columns
                ),
            ));
        }
        let mut people = vec![vec![None; header.bodyparts.len()]; header.individuals];
        for group in &header.groups {
            let at = Place {
                line: Some(line),
                frame: Some(frame),
                person: Some(group.individual),
                keypoint: Some(group.bodypart),
            };
            let cell = |column: usize, name: &str| -> Result<Option<f64>, KeypointsError> {
                let text = cells[column].trim();
                if text.is_empty() {
                    return Ok(None);
                }
                let field = || format!("column {} ({name})", column + 1);
                let value: f64 = text.parse().map_err(|_| {
                    source.value(
                        &at,
                        field(),
                        ValueProblem::NotANumber(format!(
                            "{:?}",
                            text.chars().take(24).collect::<String>()
                        )),
                    )
                })?;
                if value.is_finite() {
                    Ok(Some(value))
                } else {
                    Err(source.value(&at, field(), ValueProblem::NotFinite))
                }
            };
            let (x, y) = (cell(group.x, "x")?, cell(group.y, "y")?);
            let likelihood = group
                .likelihood
                .map(|c| cell(c, "likelihood"))
                .transpose()?;
            let keypoint = match (x, y, likelihood) {
                (None, None, _) => None,
                (Some(u), Some(v), Some(Some(confidence))) => {
                    let column = group.likelihood.unwrap_or(group.x);
                    source.keypoint((u, v, confidence), &at, || {
                        format!("column {} (likelihood)", column + 1)
                    })?
                }
                (Some(u), Some(v), None) => source.keypoint((u, v, 1.0), &at, String::new)?,
                (Some(_), Some(_), Some(None)) => {
                    return Err(source.shape(&at, "likelihood", "empty where x and y are given"));
                }
                (Some(_), None, _) | (None, Some(_), _) => {
                    return Err(source.shape(&at, "x, y", "one of the two is empty"));
                }
            };
            if let Some(slot) = people
                .get_mut(group.individual)
                .and_then(|person| person.get_mut(group.bodypart))
            {
                *slot = keypoint;
            }
        }
        let label: Vec<&str> = cells[..header.index_columns]
            .iter()
            .map(|c| c.trim())
            .filter(|c| !c.is_empty())
            .collect();
        frames.push(Keypoints2d {
            layout: layout.clone(),
            people,
            frame_label: (!label.is_empty()).then(|| label.join("/")),
        });
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    #[cfg(target_arch = "wasm32")]
    use wasm_bindgen_test::wasm_bindgen_test as test;

    use std::fmt::Write;

    use nalgebra::Point2;

    use super::*;

    /// The start of a DeepLabCut prediction (single animal, 3 bodyparts).
    const DLC_SINGLE: &str = "scorer,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000,DLC_resnet50_gaitJan12shuffle1_200000\r
bodyparts,LeftShoulder,LeftShoulder,LeftShoulder,LeftElbow,LeftElbow,LeftElbow,LeftWrist,LeftWrist,LeftWrist\r
coords,x,y,likelihood,x,y,likelihood,x,y,likelihood\r
0,641.2734375,301.9453125,0.9987,652.0166015625,398.5283203125,0.9934,655.6083984375,489.9296875,0.9712\r
1,641.9013671875,302.2001953125,0.9991,,,,656.125,491.0,0.5\r
2,642.5,302.75,0.9989,653.1,399.7,0.9901,657.0,492.5,0.0\r
";

    /// A multi-animal DeepLabCut prediction: two individuals and maDLC's
    /// `single` with a bodypart of its own.
    const DLC_MULTI: &str = "scorer,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000,DLC_dlcrnetms5_pairsMar3shuffle1_50000
individuals,person1,person1,person1,person1,person1,person1,person2,person2,person2,person2,person2,person2,single,single,single
bodyparts,nose,nose,nose,neck,neck,neck,nose,nose,nose,neck,neck,neck,ball,ball,ball
coords,x,y,likelihood,x,y,likelihood,x,y,likelihood,x,y,likelihood,x,y,likelihood
labeled-data/pairs/img000.png,310.5,120.25,0.99,305.0,190.0,0.97,820.0,131.5,0.95,818.5,201.0,0.96,560.0,700.0,0.88
labeled-data/pairs/img001.png,311.0,121.0,0.98,,,,821.5,130.0,0.94,819.0,202.5,0.95,,,
";

    #[test]
    fn deeplabcut_files_read_single_and_multi_animal() {
        let frames = read_deeplabcut_csv(DLC_SINGLE, "walkDLC_resnet50.csv").unwrap();
        assert_eq!(frames.len(), 3);
        assert_eq!(
            frames[0].layout,
            KeypointLayout::Named(vec![
                "LeftShoulder".into(),
                "LeftElbow".into(),
                "LeftWrist".into()
            ])
        );
        assert_eq!(frames[0].frame_label.as_deref(), Some("0"));
        assert_eq!(frames[0].people.len(), 1);
        let elbow = frames[0].people[0][1].unwrap();
        assert_eq!(
            elbow.position_px,
            Point2::new(652.016_601_562_5, 398.528_320_312_5)
        );
        assert!((elbow.confidence - 0.9934).abs() < 1e-15);
        assert_eq!(frames[1].people[0][1], None, "empty cells");
        assert_eq!(frames[2].people[0][2], None, "likelihood 0");
        let frames = read_deeplabcut_csv(DLC_MULTI, "pairs.csv").unwrap();
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].layout.names(), ["nose", "neck", "ball"]);
        assert_eq!(frames[0].people.len(), 3);
        assert_eq!(
            frames[0].people[1][1].unwrap().position_px,
            Point2::new(818.5, 201.0)
        );
        assert_eq!(
            frames[0].people[2][..2],
            [None, None],
            "single has only the ball"
        );
        assert!(frames[0].people[2][2].is_some());
        assert_eq!(frames[1].people[0][1], None);
        assert_eq!(
            frames[1].frame_label.as_deref(),
            Some("labeled-data/pairs/img001.png")
        );
        // Labels without likelihood, three index columns.
        let labels = "scorer,,,anna,anna\nbodyparts,,,nose,nose\ncoords,,,x,y\nlabeled-data,walk,img003.png,411.2,90.5\n";
        let frames = read_deeplabcut_csv(labels, "CollectedData_anna.csv").unwrap();
        assert_eq!(
            frames[0].frame_label.as_deref(),
            Some("labeled-data/walk/img003.png")
        );
        assert!((frames[0].people[0][0].unwrap().confidence - 1.0).abs() < 1e-15);
    }

    #[test]
    fn malformed_deeplabcut_files_are_refused_naming_the_line() {
        let file = "walkDLC_resnet50.csv";
        let read = |text: String| read_deeplabcut_csv(&text, file).unwrap_err();
        // A row cut short.
        let error = read(DLC_SINGLE.replace(",489.9296875,0.9712", ""));
        assert!(
            matches!(error, KeypointsError::Csv { line: 4, .. }),
            "{error}"
        );
        // A cell that is not a number, and NaN.
        let error = read(DLC_SINGLE.replace("398.5283203125", "3x8.5"));
        assert!(
            matches!(&error, KeypointsError::Value { at, field, problem: ValueProblem::NotANumber(_), .. }
                if at.line == Some(4) && at.keypoint == Some(1) && field == "column 6 (y)"),
            "{error}"
        );
        assert!(error.to_string().contains(file), "{error}");
        let error = read(DLC_SINGLE.replace("0.9991", "nan"));
        assert!(
            matches!(&error, KeypointsError::Value { at, problem: ValueProblem::NotFinite, .. } if at.line == Some(5)),
            "{error}"
        );
        // x without its y.
        let error = read(DLC_SINGLE.replace("656.125,491.0", "656.125,"));
        assert!(
            matches!(&error, KeypointsError::Shape { at, .. } if at.line == Some(5) && at.keypoint == Some(2)),
            "{error}"
        );
        // No coords row; a header of another tool.
        let error = read(DLC_SINGLE.replace("coords,", "coordinates,"));
        assert!(
            matches!(error, KeypointsError::Csv { line: 3, .. }),
            "{error}"
        );
        let error = read("frame,x,y\n0,1,2\n".into());
        assert!(
            matches!(error, KeypointsError::Csv { line: 1, .. }),
            "{error}"
        );
        // Coordinates out of order.
        let error = read(DLC_SINGLE.replacen("x,y,likelihood", "y,x,likelihood", 1));
        assert!(
            matches!(error, KeypointsError::Csv { line: 3, .. }),
            "{error}"
        );
        // Cut inside the header.
        let error = read(DLC_SINGLE[..DLC_SINGLE.find("coords").unwrap()].into());
        assert!(matches!(error, KeypointsError::Csv { .. }), "{error}");
        // Individuals each with their own bodyparts: a grid far larger
        // than the columns.
        let count = 40;
        let mut rows = [
            String::from("scorer"),
            String::from("individuals"),
            String::from("bodyparts"),
            String::from("coords"),
        ];
        for k in 0..count {
            for coord in ["x", "y"] {
                rows[0].push_str(",s");
                write!(rows[1], ",i{k}").unwrap();
                write!(rows[2], ",b{k}").unwrap();
                write!(rows[3], ",{coord}").unwrap();
            }
        }
        let error = read(rows.join("\n"));
        assert!(
            matches!(&error, KeypointsError::Csv { problem, .. } if problem.contains("40 individuals")),
            "{error}"
        );
    }
}
