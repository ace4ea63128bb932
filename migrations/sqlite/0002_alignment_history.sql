-- Alignment history: why each alignment was decided (the anchor, place
-- recognition, joining through a pending group, or a re-estimate), through
-- which robot when joined, and the runner-up hypothesis it beat.

ALTER TABLE alignments ADD COLUMN kind TEXT NOT NULL DEFAULT 'recognized';
ALTER TABLE alignments ADD COLUMN via TEXT;
ALTER TABLE alignments ADD COLUMN runner_up INTEGER NOT NULL DEFAULT 0;

-- Before this migration only anchors had an identity transform and no matches.
UPDATE alignments SET kind = 'anchor'
 WHERE matched_pairs = 0 AND inliers = 0 AND yaw = 0 AND tx = 0 AND ty = 0 AND tz = 0;

CREATE INDEX alignments_by_robot ON alignments (robot, id);
