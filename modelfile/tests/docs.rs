//! The examples of docs/models.md: every block marked `json5 model`
//! compiles, every block marked `json5 error=<kind>` fails with that kind.

#[test]
fn the_examples_in_the_specification_do_what_it_says() {
    let doc = include_str!("../../docs/models.md");
    let (mut good, mut bad) = (0, 0);
    let mut lines = doc.lines();
    while let Some(line) = lines.next() {
        let Some(info) = line.strip_prefix("```json5 ") else {
            continue;
        };
        let block: Vec<&str> = lines.by_ref().take_while(|l| !l.starts_with("```")).collect();
        let text = block.join("\n");
        let result = sac_modelfile::load(&text, sac_models::Origin::Inline);
        if info == "model" {
            if let Err(e) = &result {
                panic!("a model example does not load: {e}\n{text}");
            }
            good += 1;
        } else if let Some(kind) = info.strip_prefix("error=") {
            match result {
                Ok(_) => panic!("an error example loads:\n{text}"),
                Err(e) => assert_eq!(e.code(), kind, "{e}\n{text}"),
            }
            bad += 1;
        } else {
            panic!("unknown example marker {info:?}");
        }
    }
    assert!(good >= 5 && bad >= 5, "{good} model and {bad} error examples");
}
