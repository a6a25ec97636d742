"""``python -m lipsync_studio.headgen -o assets/heads/default_head.npz``: build the default head."""

from lipsync_studio.headgen.build import main

raise SystemExit(main())
