//! Dataset generation end to end: determinism, sharding, resuming, merging, reading.

use fabric_data::dataset::{finished_records, ViewSize, DATASET_FILE};
use fabric_data::generate::render_sample;
use fabric_data::{merge, Dataset, DatasetSpec, Plan, SamplerConfig, Shard, ViewSpec};
use fabric_model::Scene;
use std::collections::BTreeMap;
use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// Small views so the tests stay fast; the logic is the same at any size.
fn spec(seed: u64, count: u64) -> DatasetSpec {
    let views = ViewSpec {
        photo_size: 256,
        whole: ViewSize { size: 24, spp: 2 },
        crop: ViewSize { size: 16, spp: 1 },
    };
    DatasetSpec::new(
        seed,
        count,
        Scene::default_cylinder(),
        views,
        SamplerConfig::default(),
    )
}

fn plan(dir: &Path, seed: u64, count: u64, shard: Shard) -> Plan {
    Plan {
        dir: dir.to_path_buf(),
        spec: spec(seed, count),
        shard,
        limit: None,
    }
}

fn run(p: &Plan) -> fabric_data::Summary {
    let work = p.prepare().unwrap();
    p.run(&work, &|| {}).unwrap()
}

/// Every file of the dataset except the manifests, by relative path.
fn sample_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for b in std::fs::read_dir(dir.join("samples")).unwrap() {
        for f in std::fs::read_dir(b.unwrap().path()).unwrap() {
            let p = f.unwrap().path();
            out.insert(
                p.strip_prefix(dir).unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            );
        }
    }
    out
}

#[test]
fn same_bytes_whatever_the_shards_and_threads() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let c = tempfile::tempdir().unwrap();
    run(&plan(a.path(), 5, 7, Shard::ALL));
    for i in 0..3 {
        let s = run(&plan(b.path(), 5, 7, Shard { index: i, total: 3 }));
        assert_eq!(s.rendered, [3, 2, 2][i as usize]);
    }
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    one.install(|| run(&plan(c.path(), 5, 7, Shard::ALL)));
    let fa = sample_files(a.path());
    assert_eq!(fa.len(), 21);
    assert_eq!(fa, sample_files(b.path()));
    assert_eq!(fa, sample_files(c.path()));
    let ra = finished_records(a.path()).unwrap();
    assert_eq!(ra, finished_records(b.path()).unwrap());
    assert_eq!(ra.len(), 7);
    // A different seed gives different samples.
    let d = tempfile::tempdir().unwrap();
    run(&plan(d.path(), 6, 2, Shard::ALL));
    assert_ne!(
        finished_records(d.path()).unwrap()[&0].params,
        ra[&0].params
    );
}

#[test]
fn resumes_after_an_interruption_without_redoing_work() {
    let reference = tempfile::tempdir().unwrap();
    run(&plan(reference.path(), 3, 6, Shard::ALL));

    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut p = plan(d, 3, 6, Shard::ALL);
    p.limit = Some(3);
    let s = run(&p);
    assert_eq!((s.rendered, s.remaining), (3, 3));
    let inode = |f: &str| std::fs::metadata(d.join(f)).unwrap().ino();
    let first = fabric_data::dataset::SampleFiles::for_index(0);
    let before = inode(&first.whole);
    // Simulate a crash: a half-written manifest line and a half-written image under a
    // temporary name for a sample that has not finished.
    let manifest = d.join("manifest.jsonl");
    let mut text = std::fs::read_to_string(&manifest).unwrap();
    let half = text.lines().next().unwrap()[..50].to_string();
    text.push_str(&half);
    std::fs::write(&manifest, text).unwrap();
    let bucket = d.join("samples/00000");
    let stale = bucket.join(".fabricfit-tmp-99999-00000004_whole.png");
    std::fs::write(&stale, b"partial").unwrap();
    // A dead process's half-written dataset.json in the root (pid 4194304 > Linux's pid_max).
    let stale_root = d.join(".fabricfit-tmp-4194304-dataset.json");
    std::fs::write(&stale_root, b"{").unwrap();
    // A finished sample whose image was lost is redone.
    let lost = d.join(fabric_data::dataset::SampleFiles::for_index(1).crop);
    std::fs::remove_file(&lost).unwrap();

    p.limit = None;
    let work = p.prepare().unwrap();
    assert_eq!(work.todo().collect::<Vec<_>>(), vec![1, 3, 4, 5]);
    assert!(!stale.exists(), "stale temporary file removed");
    assert!(!stale_root.exists(), "stale root temporary file removed");
    let s = p.run(&work, &|| {}).unwrap();
    assert_eq!((s.skipped, s.rendered, s.remaining), (2, 4, 0));
    assert_eq!(
        inode(&first.whole),
        before,
        "finished sample was not rewritten"
    );
    assert_eq!(sample_files(d), sample_files(reference.path()));
    // The manifest parses completely and lists each sample (sample 1 twice: last wins).
    let recs = finished_records(d).unwrap();
    assert_eq!(
        recs.keys().copied().collect::<Vec<_>>(),
        (0..6).collect::<Vec<_>>()
    );
    assert_eq!(recs, finished_records(reference.path()).unwrap());
    // Nothing left to do; a larger count extends the dataset.
    assert_eq!(p.prepare().unwrap().todo().count(), 0);
    let more = plan(d, 3, 8, Shard::ALL);
    assert_eq!(
        more.prepare().unwrap().todo().collect::<Vec<_>>(),
        vec![6, 7]
    );
    assert_eq!(DatasetSpec::read(d).unwrap().unwrap().count, 8);
    // A smaller count keeps the dataset's and says so.
    let fewer = plan(d, 3, 4, Shard::ALL).prepare().unwrap();
    assert_eq!(fewer.kept_count, Some(8));
    assert_eq!(fewer.todo().collect::<Vec<_>>(), vec![6, 7]);
}

#[test]
fn huge_counts_stream_or_are_refused_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("ds");
    // 10⁸ with a limit: the work is found lazily, without listing every index.
    let mut p = plan(&d, 1, fabric_data::generate::MAX_COUNT, Shard::ALL);
    p.limit = Some(1);
    let w = p.prepare().unwrap();
    assert_eq!(
        (w.take, w.remaining_after),
        (1, fabric_data::generate::MAX_COUNT - 1)
    );
    assert_eq!(w.todo().collect::<Vec<_>>(), vec![0]);
    // Beyond what a dataset can hold: refused, and nothing is written.
    let e = dir.path().join("e");
    let mut p = plan(&e, 1, 1_000_000_000_000, Shard::ALL);
    p.limit = Some(1);
    assert!(p.prepare().err().unwrap().to_string().contains("can hold"));
    assert!(!e.exists());
}

#[test]
fn manifest_and_files_agree() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run(&plan(d, 11, 4, Shard::ALL));
    let sp = DatasetSpec::read(d).unwrap().unwrap();
    let scene = sp.views.photo_scene(&sp.scene).unwrap();
    for (i, r) in finished_records(d).unwrap() {
        assert_eq!(r.index, i);
        assert_eq!(r.seed, sp.sample_seed(i));
        let params = fabric_model::FabricParams::from_json_str(
            &std::fs::read_to_string(d.join(&r.files.params)).unwrap(),
        )
        .unwrap();
        assert_eq!(params, r.params);
        let whole = image::open(d.join(&r.files.whole)).unwrap();
        assert_eq!((whole.width(), whole.height()), (24, 24));
        let crop = image::open(d.join(&r.files.crop)).unwrap();
        assert_eq!((crop.width(), crop.height()), (16, 16));
        // Rendering the record's parameters again gives the stored bytes.
        let (p2, w2, c2) = render_sample(&sp, &scene, i).unwrap();
        assert_eq!(p2, r.params);
        assert_eq!(w2, std::fs::read(d.join(&r.files.whole)).unwrap());
        assert_eq!(c2, std::fs::read(d.join(&r.files.crop)).unwrap());
    }
}

#[test]
fn bad_plans_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("ds");
    let e = plan(&d, 1, 0, Shard::ALL)
        .prepare()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("count"), "{e}");
    run(&plan(&d, 1, 2, Shard::ALL));
    let e = plan(&d, 2, 2, Shard::ALL)
        .prepare()
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("seed 1") && e.contains("not 2"), "{e}");
    let mut other = plan(&d, 1, 2, Shard::ALL);
    other.spec.views.crop.spp = 2;
    assert!(other.prepare().err().unwrap().to_string().contains("view"));
    // A file where the folder should be, a folder under a file, a foreign non-empty folder.
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    assert!(plan(&file, 1, 2, Shard::ALL)
        .prepare()
        .err()
        .unwrap()
        .to_string()
        .contains("not a folder"));
    assert!(plan(&file.join("sub"), 1, 2, Shard::ALL)
        .prepare()
        .err()
        .unwrap()
        .to_string()
        .contains("cannot create"));
    let foreign = dir.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), b"mine").unwrap();
    assert!(plan(&foreign, 1, 2, Shard::ALL)
        .prepare()
        .err()
        .unwrap()
        .to_string()
        .contains("not empty"));
    assert!(!foreign.join(DATASET_FILE).exists());
}

#[test]
fn shards_merge_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run(&plan(d, 8, 10, Shard { index: 0, total: 2 }));
    assert!(merge(d)
        .unwrap_err()
        .to_string()
        .contains("missing 5 of 10"));
    // The reader combines shards without a merge.
    assert_eq!(Dataset::open(d).unwrap().len(), 5);
    run(&plan(d, 8, 10, Shard { index: 1, total: 2 }));
    let before = Dataset::open(d).unwrap().records;
    assert_eq!(merge(d).unwrap(), 10);
    let names: Vec<_> = fabric_data::dataset::manifest_paths(d).unwrap();
    assert_eq!(names, vec![d.join("manifest.jsonl")]);
    let ds = Dataset::open(d).unwrap();
    assert_eq!(ds.records, before);
    assert_eq!(
        ds.records.iter().map(|r| r.index).collect::<Vec<_>>(),
        (0..10).collect::<Vec<_>>()
    );

    // Deterministic split, stable as the dataset grows.
    let split = ds.split(0.3);
    assert_eq!(split.train.len() + split.validation.len(), 10);
    assert_eq!(split, ds.split(0.3));
    let small = Dataset {
        dir: ds.dir.clone(),
        spec: ds.spec.clone(),
        records: ds.records[..6].to_vec(),
    };
    let s6 = small.split(0.3);
    let val_idx = |s: &fabric_data::Split, d: &Dataset| {
        s.validation
            .iter()
            .map(|&k| d.records[k].index)
            .collect::<Vec<_>>()
    };
    let v10: Vec<u64> = val_idx(&split, &ds)
        .into_iter()
        .filter(|&i| i < 6)
        .collect();
    assert_eq!(val_idx(&s6, &small), v10);

    // Batches: shapes, linear values, targets, and shuffling that keeps every sample once.
    let all: Vec<usize> = (0..ds.len()).collect();
    let batches: Vec<_> = ds
        .batches(&all, 4, Some(1))
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(
        batches.iter().map(|b| b.indices.len()).collect::<Vec<_>>(),
        vec![4, 4, 2]
    );
    let mut seen: Vec<u64> = batches.iter().flat_map(|b| b.indices.clone()).collect();
    assert_ne!(seen, (0..10).collect::<Vec<_>>(), "shuffled");
    seen.sort();
    assert_eq!(seen, (0..10).collect::<Vec<_>>());
    let b = &batches[0];
    assert_eq!(b.whole.len(), 4 * 3 * 24 * 24);
    assert_eq!(b.crop.len(), 4 * 3 * 16 * 16);
    assert_eq!(b.targets.len(), 4 * fabric_data::targets::TARGET_COUNT);
    assert!(b.whole.iter().all(|v| (0.0..=1.0).contains(v)));
    let k = ds
        .records
        .iter()
        .position(|r| r.index == b.indices[0])
        .unwrap();
    let s = ds.load(k).unwrap();
    assert_eq!(&b.whole[..3 * 24 * 24], &s.whole.data[..]);
    assert_eq!(
        &b.targets[..20],
        &fabric_data::targets::normalise(&ds.records[k].params)[..]
    );
    // The decoded crop is the linear render, to 8-bit sRGB precision.
    let sp = &ds.spec;
    let scene = sp.views.photo_scene(&sp.scene).unwrap();
    let img = fabric_model::render(
        &ds.records[k].params,
        &scene,
        &sp.views
            .settings(fabric_data::dataset::View::Crop, ds.records[k].seed),
        None,
    )
    .unwrap();
    let plane = 16 * 16;
    for (i, px) in img.rgb.iter().enumerate() {
        for (c, v) in px.iter().enumerate() {
            assert!((s.crop.data[c * plane + i] - v.min(1.0)).abs() < 0.01);
        }
    }
}
