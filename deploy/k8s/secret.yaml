# Replace the token before applying (at least 16 visible ASCII characters):
#   kubectl -n granflux create secret generic granflux-token --from-file=token=./token --dry-run=client -o yaml
apiVersion: v1
kind: Secret
metadata:
  name: granflux-token
  namespace: granflux
type: Opaque
stringData:
  token: CHANGE-ME-to-a-long-random-secret
