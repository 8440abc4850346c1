"""The fence parser of the doc-block tests: languages, markers, console prompts, indentation."""

from __future__ import annotations

import fences
import pytest

PAGE = """\
# A page

```bash
make evaluate
```

<!-- docs: skip (needs an S3 bucket) -->
```bash
morpinet-data ingest-sync fleet.yaml --out-dir s3://bucket/fleet
```

<!-- docs: slow -->

```sh
make evaluate PIPELINE=paper
```

<!-- docs: file pipelines/mine.yaml -->
```yaml
name: mine
```

```yaml
not: run
```

1. In a list:

    ```python
    print("indented")
    ```

```console
$ morpinet-data --version \\
    --quiet
morpinet-data 0.1.0
$ ls build
```
"""


def test_blocks_modes_and_text() -> None:
    blocks = fences.parse(PAGE, "page.md")
    assert [(b.line, b.lang, b.mode) for b in blocks] == [
        (3, "bash", "run"),
        (8, "bash", "skip"),
        (14, "sh", "slow"),
        (19, "yaml", "file"),
        (23, "yaml", "other"),
        (29, "python", "run"),
        (33, "console", "run"),
    ]
    assert blocks[1].reason == "needs an S3 bucket"
    assert blocks[3].path == "pipelines/mine.yaml" and blocks[3].code == "name: mine\n"
    assert blocks[5].code == 'print("indented")\n'
    assert blocks[6].script() == "morpinet-data --version \\\n    --quiet\nls build\n"
    assert blocks[0].id == "page.md:3"


def test_skip_without_reason_and_unknown_markers_are_errors() -> None:
    with pytest.raises(fences.FenceError, match=r"page.md:1: unknown docs marker 'skip'"):
        fences.parse("<!-- docs: skip -->\n```bash\nls\n```\n", "page.md")
    with pytest.raises(fences.FenceError, match="unknown docs marker 'fast'"):
        fences.parse("<!-- docs: fast -->\n```bash\nls\n```\n", "page.md")
    with pytest.raises(fences.FenceError, match="'slow' marker on a yaml block"):
        fences.parse("<!-- docs: slow -->\n```yaml\na: 1\n```\n", "page.md")
    with pytest.raises(fences.FenceError, match=r"page\.md:2: fence not closed"):
        fences.parse("text\n```bash\nls\n", "page.md")


def test_a_page_names_the_extras_its_commands_need() -> None:
    text = "# p\n\n<!-- docs: page needs rosbags moto -->\n\n```bash\necho hi\n```\n"
    assert fences.page_needs(text) == ("rosbags", "moto")
    (block,) = fences.parse(text, "p.md")
    assert block.mode == "run"  # the page marker is not the block's marker
    assert fences.page_needs("# p\n\n```bash\necho hi\n```\n") == ()
