"""HEDAC potential field planner (alpha laplace u = beta u - m, Neumann boundary) and a boustrophedon lawnmower baseline."""
