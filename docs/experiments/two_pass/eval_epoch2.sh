#!/bin/bash
# epoch 2 of the mix_random run (resumed from epoch 1), scored as epoch 1 was, with the measuring rules of its
# commit (the target by its centre stem, the stem from the dense map, the stem-depth check)
C=runs/candidate_random2 E=runs/eval_random2 bash "$(dirname "$0")/eval_epoch1.sh"
