//! Reader tests: every format, and every kind of bad input naming file, line and field.

use super::*;
use std::path::PathBuf;

fn tmp(name: &str, contents: &[u8]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tka-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, contents).unwrap();
    p
}

fn err(name: &str, contents: &[u8]) -> String {
    let p = tmp(name, contents);
    let e = read_model(&p).unwrap_err().to_string();
    assert!(e.contains(name), "error does not name the file: {e}");
    e
}

const PLY_ASCII: &str = "ply
format ascii 1.0
comment two triangles
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
property uchar region
element face 1
property list uchar int vertex_indices
end_header
0 0 0 0 0 1 1
10 0 0 0 0 1 1
10 10 0 0 0 2 2
0 10 0 0 0 1 4
4 0 1 2 3
";

#[test]
fn ply_ascii_with_normals_faces_and_regions() {
    let m = read_model(&tmp("a.ply", PLY_ASCII.as_bytes())).unwrap();
    assert_eq!(m.points.len(), 4);
    assert!(
        (m.points[1].x - 0.010).abs() < 1e-12,
        "millimetres become metres"
    );
    assert_eq!(m.triangles.as_deref(), Some(&[[0, 1, 2], [0, 2, 3]][..]));
    assert_eq!(m.regions.as_deref(), Some(&[1, 1, 2, 4][..]));
    let n = m.normals.unwrap();
    assert!((n[2].norm() - 1.0).abs() < 1e-12, "normals are normalised");
}

#[test]
fn ply_binary_round_trip() {
    let model = Model {
        points: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.01, 0.0, 0.0),
            Point3::new(0.0, 0.02, 0.003),
        ],
        normals: Some(vec![Vector3::z(); 3]),
        triangles: Some(vec![[0, 1, 2]]),
        regions: Some(vec![1, 2, 4]),
    };
    for enc in [PlyEncoding::BinaryLittleEndian, PlyEncoding::Ascii] {
        let p = tmp("rt.ply", b"");
        write_ply(&p, &model, enc).unwrap();
        let back = read_model(&p).unwrap();
        assert_eq!(back.triangles, model.triangles);
        assert_eq!(back.regions, model.regions);
        for (a, b) in back.points.iter().zip(&model.points) {
            assert!((a - b).norm() < 1e-12);
        }
    }
}

#[test]
fn ply_errors_name_line_and_field() {
    let nan = PLY_ASCII.replace("10 10 0 0 0 2 2", "10 nan 0 0 0 2 2");
    let e = err("nan.ply", nan.as_bytes());
    assert!(
        e.contains(":17: vertex 2: malformed line '10 nan 0 0 0 2 2'"),
        "{e}"
    );
    let bad = PLY_ASCII.replace("4 0 1 2 3", "4 0 1 x 3");
    let e = err("word.ply", bad.as_bytes());
    assert!(e.contains(":19: face 0"), "{e}");
    let hdr = PLY_ASCII.replace("property float y", "property flot y");
    let e = err("hdr.ply", hdr.as_bytes());
    assert!(e.contains(":6: ply header"), "{e}");
    // Binary NaN: named by element and property.
    let model = Model {
        points: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.01, f64::NAN, 0.0),
            Point3::new(0.0, 0.01, 0.01),
        ],
        ..Model::default()
    };
    let p = tmp("nanbin.ply", b"");
    write_ply(&p, &model, PlyEncoding::BinaryLittleEndian).unwrap();
    let e = read_model(&p).unwrap_err().to_string();
    assert!(e.contains("vertex 1 y: not finite"), "{e}");
    let truncated = &PLY_ASCII[..PLY_ASCII.find("0 10 0").unwrap()];
    let e = err("trunc.ply", truncated.as_bytes());
    assert!(e.contains("trunc.ply"), "{e}");
    let range = PLY_ASCII.replace("4 0 1 2 3", "3 0 1 9");
    let e = err("range.ply", range.as_bytes());
    assert!(e.contains("face 0") && e.contains("out of range"), "{e}");
    let region = PLY_ASCII
        .replace("property uchar region", "property int region")
        .replace("0 10 0 0 0 1 4", "0 10 0 0 0 1 300");
    assert!(err("region.ply", region.as_bytes()).contains("region"));
    let zero = PLY_ASCII.replace("10 0 0 0 0 1 1", "10 0 0 0 0 0 1");
    assert!(err("zero.ply", zero.as_bytes()).contains("zero length"));
    // Binary, cut short.
    let model = Model {
        points: (0..50)
            .map(|i| Point3::new(i as f64 * 0.001, 0.0, (i % 7) as f64 * 0.001))
            .collect(),
        ..Model::default()
    };
    let p = tmp("cut.ply", b"");
    write_ply(&p, &model, PlyEncoding::BinaryLittleEndian).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let e = err("cut2.ply", &bytes[..bytes.len() - 30]);
    assert!(e.contains("truncated"), "{e}");
}

#[test]
fn metres_are_refused() {
    let m = PLY_ASCII
        .replace("\n10 0 0 ", "\n0.1 0 0 ")
        .replace("\n10 10 0 ", "\n0.1 0.1 0 ")
        .replace("\n0 10 0 ", "\n0 0.1 0 ");
    let e = err("metres.ply", m.as_bytes());
    assert!(e.contains("metres"), "{e}");
    let e = read_points(&tmp("m.csv", b"0.01,0.02,0.03\n0.02,0.01,0.0\n")).unwrap_err();
    assert!(matches!(e, Error::LooksLikeMetres { .. }), "{e}");
}

fn ascii_stl(facets: &[[[f32; 3]; 3]]) -> String {
    let mut s = String::from("solid test\n");
    for f in facets {
        s.push_str("facet normal 0 0 1\nouter loop\n");
        for v in f {
            s.push_str(&format!("vertex {} {} {}\n", v[0], v[1], v[2]));
        }
        s.push_str("endloop\nendfacet\n");
    }
    s.push_str("endsolid test\n");
    s
}

fn binary_stl(facets: &[[[f32; 3]; 3]]) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(facets.len() as u32).to_le_bytes());
    for f in facets {
        for _ in 0..3 {
            b.extend_from_slice(&0f32.to_le_bytes());
        }
        for v in f {
            for c in v {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

const SQUARE: [[[f32; 3]; 3]; 2] = [
    [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]],
    [[0.0, 0.0, 0.0], [10.0, 10.0, 0.0], [0.0, 10.0, -0.0]],
];

#[test]
fn stl_ascii_and_binary_deduplicate_vertices() {
    for (name, bytes) in [
        ("a.stl", ascii_stl(&SQUARE).into_bytes()),
        ("b.stl", binary_stl(&SQUARE)),
    ] {
        let m = read_model(&tmp(name, &bytes)).unwrap();
        assert_eq!(
            m.points.len(),
            4,
            "{name}: shared corners merged (also -0 = +0)"
        );
        assert_eq!(m.triangles.as_deref(), Some(&[[0, 1, 2], [0, 2, 3]][..]));
    }
}

#[test]
fn stl_errors() {
    let mut nan = SQUARE;
    nan[1][2][1] = f32::NAN;
    let e = err("nan.stl", &binary_stl(&nan));
    assert!(
        e.contains("facet 1 vertex 2") && e.contains("not finite"),
        "{e}"
    );
    let b = binary_stl(&SQUARE);
    let e = err("cut.stl", &b[..b.len() - 20]);
    assert!(e.contains("facet 1"), "{e}");
    assert!(err("empty.stl", b"").contains("empty"));
}

/// A binary STL longer than one chunk of the streaming reader reads as its bytes parse, and
/// a bad facet in a later chunk is named by its number.
#[test]
fn a_binary_stl_read_in_chunks_is_the_stl_parsed_whole() {
    // A strip of 3,000 facets over 1,502 vertices: two chunks and part of a third.
    let facets: Vec<[[f32; 3]; 3]> = (0..3000)
        .map(|k| {
            let (i, up) = ((k / 2) as f32, k % 2 == 1);
            let z = 0.01 * (i * 0.3).sin();
            if up {
                [[i, 0.0, z], [i + 1.0, 10.0, z], [i, 10.0, z]]
            } else {
                [[i, 0.0, z], [i + 1.0, 0.0, z], [i + 1.0, 10.0, z]]
            }
        })
        .collect();
    let bytes = binary_stl(&facets);
    let path = tmp("strip.stl", &bytes);
    let read = read_model(&path).unwrap();
    assert_eq!(read, parse_model(&path, &bytes).unwrap());
    assert_eq!(read.triangles.as_ref().map(Vec::len), Some(3000));
    let mut bad = facets;
    bad[2900][1][2] = f32::INFINITY;
    let e = err("bad-strip.stl", &binary_stl(&bad));
    assert!(
        e.contains("facet 2900 vertex 1") && e.contains("not finite"),
        "{e}"
    );
}

#[test]
fn csv_and_xyz_with_headers_and_comments() {
    let p = tmp(
        "d.csv",
        b"# digitized\nx_mm, y_mm ,z_mm,label\n1,2,3,a\n\"4\",5,6,b # trailing\n\n7,8,9,c\n",
    );
    let pts = read_points(&p).unwrap();
    assert_eq!(pts.len(), 3);
    assert!((pts[1] - Point3::new(0.004, 0.005, 0.006)).norm() < 1e-15);
    let p = tmp("d.xyz", b"# x y z\n1 2 3\n4\t5   6 # note\n7,8,9\n");
    assert_eq!(read_points(&p).unwrap().len(), 3);
    let p = tmp("reordered.csv", b"z,y,x\n3,2,1\n30,20,10\n");
    assert!((read_points(&p).unwrap()[0] - Point3::new(0.001, 0.002, 0.003)).norm() < 1e-15);
}

#[test]
fn csv_errors_name_file_line_and_field() {
    let e = read_points(&tmp("bad.csv", b"x,y,z\n1,2,3\n4,abc,6\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.csv:3: y: not a number: 'abc'"), "{e}");
    let e = read_points(&tmp("inf.xyz", b"1 2 3\n4 5 inf\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("inf.xyz:2: z: not finite"), "{e}");
    let e = read_points(&tmp("short.csv", b"1,2,3\n4,5\n"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("short.csv:2") && e.contains("expected 3 fields"),
        "{e}"
    );
    let e = read_points(&tmp("hdr.csv", b"a,b,c\n1,2,3\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("hdr.csv:1: header") && e.contains("'x'"), "{e}");
    let e = read_points(&tmp("none.csv", b"# only a comment\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no points"), "{e}");
    let e = read_points(&tmp("file.obj", b"v 1 2 3\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown file type"), "{e}");
    let e = read_points(Path::new("/nonexistent/x.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/x.csv"), "{e}");
}

/// A reader that opens a points file while it is being rewritten sees the old points or the
/// new ones, never a truncated or half-written file (the writers write a temporary file and
/// rename it).
#[test]
fn a_reader_never_sees_half_a_rewritten_points_file() {
    let dir = std::env::temp_dir().join(format!("tka-io-atomic-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("data.csv");
    let n = 20_000;
    let points: Vec<Point3<f64>> = (0..n)
        .map(|i| Point3::new(i as f64 * 1e-5, 0.1 + i as f64 * 1e-6, 0.2))
        .collect();
    write_points_csv(&path, &points).unwrap();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let (path, done) = (path.clone(), done.clone());
        std::thread::spawn(move || {
            let mut reads = 0;
            while !done.load(std::sync::atomic::Ordering::Acquire) || reads == 0 {
                match read_points(&path) {
                    Ok(p) => assert_eq!(p.len(), n),
                    Err(e) => panic!("read while it was rewritten: {e}"),
                }
                reads += 1;
            }
            reads
        })
    };
    for _ in 0..10 {
        write_points_csv(&path, &points).unwrap();
    }
    done.store(true, std::sync::atomic::Ordering::Release);
    let reads = reader.join().unwrap();
    assert!(reads > 0);
    // No temporary file is left behind.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["data.csv"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The one point-list writer: its bytes (the header, millimetres, the decimals asked for) are
/// what the three writers it replaced wrote, and what it writes reads back.
#[test]
fn the_points_writer_writes_millimetres_with_the_decimals_asked_for() {
    let dir = std::env::temp_dir().join(format!("tka-io-csv-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let points = [
        Point3::new(0.0123456789, -0.5, 1e-9),
        Point3::new(0.6, 0.000_05, -0.25),
    ];
    let six = dir.join("six.csv");
    write_points_csv(&six, &points).unwrap();
    assert_eq!(
        std::fs::read_to_string(&six).unwrap(),
        "x,y,z\n12.345679,-500.000000,0.000001\n600.000000,0.050000,-250.000000\n"
    );
    let four = dir.join("four.csv");
    super::write_points_csv_mm(&four, points.iter(), 4).unwrap();
    assert_eq!(
        std::fs::read_to_string(&four).unwrap(),
        "x,y,z\n12.3457,-500.0000,0.0000\n600.0000,0.0500,-250.0000\n"
    );
    let back = read_points(&four).unwrap();
    assert!(
        (back[0] - Point3::new(0.0123457, -0.5, 0.0)).norm() < 1e-12,
        "{back:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_model_restricted_to_regions_keeps_their_points_and_whole_triangles() {
    let model = Model {
        points: (0..4)
            .map(|i| Point3::new(f64::from(i), f64::from(i * i), 0.0))
            .collect(),
        normals: Some(vec![Vector3::z(); 4]),
        triangles: Some(vec![[0, 1, 2], [1, 2, 3]]),
        regions: Some(vec![1, 1, 1, 4]),
    };
    let r = model.restricted_to(&[1]).unwrap();
    assert_eq!(r.points, model.points[..3]);
    assert_eq!(r.triangles, Some(vec![[0, 1, 2]]));
    assert_eq!(r.regions, Some(vec![1, 1, 1]));
    assert_eq!(r.normals.unwrap().len(), 3);
    // Renumbered: keeping region 4 alone keeps no triangle, its one point as index 0.
    let only4 = model.restricted_to(&[4]).unwrap();
    assert_eq!(only4.points, vec![model.points[3]]);
    assert_eq!(only4.triangles, Some(vec![]));
    assert!(model.restricted_to(&[7]).is_none());
    assert!(
        Model {
            regions: None,
            ..model.clone()
        }
        .restricted_to(&[1])
        .is_none()
    );
}
